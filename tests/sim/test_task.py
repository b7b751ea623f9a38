"""Pure task code: Eq. (26)/(27) reward, success, observation layout and bounds."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ur5_sim_bridge.envs import EnvConfig, task

CFG = EnvConfig()


def test_reward_eq26_by_hand() -> None:
    b = np.array([0.5, 0.0, 0.02])
    g = b + [0.0, 0.0, 0.10]  # d(b, g) = 0.1 -> 10 / 0.1 = 100
    y = b + [-0.2, 0.0, 0.0]  # d(b, y) = 0.2 -> 10 / 0.2 = 50
    assert task.reward(b, g, y, False, CFG) == pytest.approx(150.0)


def test_reward_eq27_collision_penalty() -> None:
    b = np.array([0.5, 0.0, 0.02])
    g = b + [0.0, 0.3, 0.4]  # 0.5 -> 20
    y = b + [0.0, 0.0, 0.25]  # 0.25 -> 40
    assert task.reward(b, g, y, True, CFG) == pytest.approx(20.0 + 40.0 - 1000.0)


def test_penalised_collision_follows_eq26_and_eq27() -> None:
    """e3 applies to contacts in the obstacle task; without obstacles only when enabled."""
    legacy = EnvConfig(e3_without_obstacles=True)
    assert not CFG.e3_without_obstacles
    table = [(c, o, task.penalised_collision(c, o, CFG), task.penalised_collision(c, o, legacy))
             for c in (False, True) for o in (False, True)]
    assert table == [(False, False, False, False), (False, True, False, False),
                     (True, False, False, True), (True, True, True, True)]
    with pytest.raises(ValueError, match="e3_without_obstacles"):
        EnvConfig(e3_without_obstacles=1)  # type: ignore[arg-type]


def test_reward_truncates_small_distances() -> None:
    b = np.array([0.4, 0.1, 0.02])
    # Both distances below min_distance (0.02): each term is e / 0.02 = 500.
    assert task.reward(b, b + [0.001, 0, 0], b, False, CFG) == pytest.approx(1000.0)
    cfg = SimpleNamespace(e1=1.0, e2=2.0, e3=5.0, min_distance=0.1)
    assert task.reward(b, b, b + [0.0, 0.0, 0.4], True, cfg) == pytest.approx(1 / 0.1 + 2 / 0.4 - 5.0)


def test_reward_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="object_pos"):
        task.reward([0.0, 0.0], [0, 0, 0], [0, 0, 0], False, CFG)
    with pytest.raises(ValueError, match="NaN"):
        task.reward([0.0, np.nan, 0.0], [0, 0, 0], [0, 0, 0], False, CFG)


def test_is_success_boundary() -> None:
    y = np.array([0.45, 0.1, 0.02])
    assert task.is_success(y + [0.0, 0.0299, 0.0], y, CFG)
    assert not task.is_success(y + [0.0, 0.0301, 0.0], y, CFG)


@pytest.mark.parametrize("obstacles, dim", [(None, 15), (np.zeros((2, 3)), 21), (np.zeros(6), 21)])
def test_build_observation_layout(obstacles, dim) -> None:  # type: ignore[no-untyped-def]
    q = np.arange(6) * 0.1
    obs = task.build_observation(q, [1, 2, 3], [4, 5, 6], [7, 8, 9], obstacles)
    assert obs.shape == (dim,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[:15], [*q, 1, 2, 3, 4, 5, 6, 7, 8, 9], rtol=1e-6)


def test_build_observation_errors_name_the_argument() -> None:
    with pytest.raises(ValueError, match="joints"):
        task.build_observation(np.zeros(5), [0, 0, 0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="target"):
        task.build_observation(np.zeros(6), [0, 0, 0], [0, 0, 0], [0, np.inf, 0])
    with pytest.raises(ValueError, match="obstacles"):
        task.build_observation(np.zeros(6), [0, 0, 0], [0, 0, 0], [0, 0, 0], np.zeros((3, 3)))


def test_build_observation_clips_to_bounds() -> None:
    low, high = task.observation_bounds(CFG, obstacles=False)
    obs = task.build_observation(np.zeros(6), [0, 0, 10.0], [0, 0, 0], [0.4, 0.1, 0.02], low=low, high=high)
    assert obs[8] == high[8]


@pytest.mark.parametrize("obstacles, dim", [(False, 15), (True, 21)])
def test_observation_bounds_are_finite_and_tight(obstacles: bool, dim: int) -> None:
    low, high = task.observation_bounds(CFG, obstacles)
    assert low.shape == high.shape == (dim,)
    assert np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)
    home = np.asarray(CFG.home_q)
    span = CFG.max_episode_steps * CFG.max_joint_step
    limits = np.array([2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3)
    np.testing.assert_allclose(low[:6], np.maximum(home - span, -limits), rtol=1e-6)
    np.testing.assert_allclose(high[:6], np.minimum(home + span, limits), rtol=1e-6)
    (x0, x1), (y0, y1) = CFG.target_region
    np.testing.assert_allclose([low[12], high[12], low[13], high[13]], [x0, x1, y0, y1], rtol=1e-6)
    assert high[6] <= task.REACH + 1e-6 and low[8] >= CFG.table_top_z - 0.05 - 1e-6


def test_reach_bound_holds() -> None:
    from ur5_sim_bridge.envs.kinematics import gripper_centre

    rng = np.random.default_rng(0)
    r = max(np.linalg.norm(gripper_centre(q) - [0, 0, 0.089159]) for q in rng.uniform(-np.pi, np.pi, (5000, 6)))
    assert r <= task.REACH


def test_progress_reward_is_potential_based_and_bounded() -> None:
    """reward_mode progress: progress_scale * (Phi(s') - Phi(s)), Phi = -(d_bg + d_by), plus
    the grasp event and the place state, minus e3 on a penalised contact; the sum over an
    episode telescopes to the potential difference plus the bonuses (no per-step income)."""
    from dataclasses import replace

    from ur5_sim_bridge.envs import EnvConfig
    from ur5_sim_bridge.envs.task import progress_reward, reward_bounds

    cfg = replace(EnvConfig(), reward_mode="progress", progress_scale=50.0, grasp_bonus=3.0, place_bonus=7.0)
    assert progress_reward(0.3, 0.2, 0.25, 0.2, False, False, False, cfg) == pytest.approx(50.0 * 0.05)
    assert progress_reward(0.3, 0.2, 0.3, 0.2, True, False, False, cfg) == pytest.approx(3.0)
    assert progress_reward(0.0, 0.0, 0.0, 0.0, False, True, True, cfg) == pytest.approx(7.0 - cfg.e3)
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 0.8, size=(21, 2))
    total = sum(progress_reward(*d[t], *d[t + 1], False, False, False, cfg) for t in range(20))
    assert total == pytest.approx(50.0 * (d[0].sum() - d[-1].sum()))  # telescopes: nothing for surviving
    lo, hi = reward_bounds(cfg)
    for row in rng.uniform(0, 1.6, size=(500, 4)):
        for g, s, c in ((True, True, False), (False, False, True)):
            assert lo <= progress_reward(*row, g, s, c, cfg) <= hi
    with pytest.raises(ValueError, match="reward_mode"):
        replace(EnvConfig(), reward_mode="dense")


def _assert_reward_gradient_is_central_differences(model, o, a, h: float, rel: float, abs_: float):  # type: ignore[no-untyped-def]
    """The autograd action gradient of ``model(o, a)[1]`` (one row) against central
    differences of step ``h``; returns the gradient."""
    import torch

    model(o, a)[1].sum().backward()
    assert a.grad is not None
    for j in range(a.shape[1]):
        e = torch.zeros_like(a)
        e[0, j] = h
        fd = (model(o, a.detach() + e)[1] - model(o, a.detach() - e)[1]) / (2 * h)
        assert float(a.grad[0, j]) == pytest.approx(float(fd[0]), rel=rel, abs=abs_)
    return a.grad


def test_lookahead_model_is_the_commanded_step_and_eq26_at_it() -> None:
    """``lookahead_model`` against independent references: the numpy forward kinematics of
    the commanded joint target, ``task.reward`` of the default ``EnvConfig`` at the
    predicted positions (cube carried when within the held radius, left otherwise), and its
    action gradient against central finite differences."""
    import torch

    from ur5_sim_bridge.envs.kinematics import HOME_Q, gripper_centre

    rng = np.random.default_rng(3)
    cfg = EnvConfig()
    rows, acts = [], []
    for k in range(6):
        q = np.asarray(HOME_Q) + rng.uniform(-0.3, 0.3, size=6)
        g = gripper_centre(q)
        near = k % 2 == 0  # held: the cube 1 cm from the gripper centre; else 10 cm away
        b = g + (np.array([0.0, 0.0, -0.01]) if near else np.array([0.06, -0.08, 0.0]))
        y = np.array([0.1, -0.5, 0.05])
        rows.append(np.concatenate([q, g, b, y]))
        acts.append(rng.uniform(-1.2, 1.2, size=6))
    obs, act = np.array(rows), np.array(acts)
    nxt, r = task.lookahead_model(torch.as_tensor(obs), torch.as_tensor(act))
    for i in range(len(obs)):
        q2 = obs[i, :6] + cfg.max_joint_step * np.clip(act[i], -1, 1)
        g2 = gripper_centre(q2)
        b2 = obs[i, 9:12] + (g2 - obs[i, 6:9]) * (i % 2 == 0)
        np.testing.assert_allclose(nxt[i].numpy(), np.concatenate([q2, g2, b2, obs[i, 12:]]), atol=1e-9)
        assert float(r[i]) == pytest.approx(task.reward(b2, g2, obs[i, 12:15], False, cfg), rel=1e-9)
    # gradient in the action: central differences of the reward (away from the clip and the 1/d truncation)
    o = torch.as_tensor(obs[1:2])
    a = torch.as_tensor(np.clip(act[1:2], -0.9, 0.9), dtype=torch.float64).requires_grad_(True)
    _assert_reward_gradient_is_central_differences(task.lookahead_model, o, a, 1e-6, rel=1e-5, abs_=1e-6)


def test_lookahead_model_contact_is_the_fingertips_reaching_the_table() -> None:
    """``lookahead_model_contact``: the same step as ``lookahead_model``; the continuation is
    0.5 with the fingertips (``FINGERTIP_BELOW_CENTRE`` under the predicted gripper centre) at
    the table top, ~1 a centimetre above it, ~0 a centimetre into it (a closed form of the
    predicted height, here set through the joints of the numpy inverse kinematics)."""
    import torch

    from ur5_sim_bridge.envs.kinematics import (
        FINGERTIP_BELOW_CENTRE,
        HOME_Q,
        gripper_centre,
        ik_tcp,
    )

    cfg = EnvConfig()
    rows = []
    for dz in (0.0, 0.01, -0.01):
        goal = np.array([0.45, -0.1, cfg.table_top_z + FINGERTIP_BELOW_CENTRE + dz])
        q, ok = ik_tcp(goal, None, np.asarray(HOME_Q))
        g = gripper_centre(q)
        assert ok and abs(g[2] - goal[2]) < 1e-4
        rows.append(np.concatenate([q, g, g + np.array([0.1, 0.0, 0.0]), np.array([0.1, -0.5, 0.02])]))
    obs = torch.as_tensor(np.array(rows))
    zero = torch.zeros((3, 6), dtype=torch.float64)
    nxt, r, cont = task.lookahead_model_contact(obs, zero)
    nxt0, r0 = task.lookahead_model(obs, zero)
    assert torch.equal(nxt, nxt0) and torch.equal(r, r0)
    np.testing.assert_allclose(cont.numpy(), [0.5, 1.0, 0.0], atol=1e-2)
    # the table top comes from the state (the target's height less half the cube): the same
    # gripper over a table 1 cm higher is 1 cm lower over it
    higher = obs.clone()
    higher[:, 14] += 0.01
    np.testing.assert_allclose(task.lookahead_model_contact(higher, zero)[2].numpy(), [0.0, 0.5, 0.0], atol=1e-2)


def test_lookahead_model_contact_sees_the_obstacle_boxes() -> None:
    """The obstacle term of ``lookahead_model_contact`` (21-D states) against a closed form of
    two boxes touching: the gripper footprint (``GRIPPER_HALF_XY_OPEN``; ``..._HOLDING`` from
    the held cube's bottom) around the gripper centre set through the numpy inverse
    kinematics, the obstacle ``EnvConfig.obstacle_size`` on the table. Continuation 0.5 at
    each touching pose (from above, from the side, carrying the cube), ~1 a centimetre clear,
    ~0 a centimetre in; the reward is Eq. (27)'s expectation ``r^ - e3 (1 - c)``; the
    15-D state with the same gripper sees no obstacle; the action gradient is central
    finite differences."""
    import torch

    from ur5_sim_bridge.envs.kinematics import (
        FINGERTIP_BELOW_CENTRE,
        GRIPPER_HALF_XY_HOLDING,
        GRIPPER_HALF_XY_OPEN,
        HOME_Q,
        gripper_centre,
        ik_tcp,
    )

    cfg = EnvConfig()
    ox, oy = 0.50, 0.05
    top = cfg.table_top_z + cfg.obstacle_size[2]
    o1 = np.array([ox, oy, cfg.table_top_z + 0.5 * cfg.obstacle_size[2]])
    o2 = np.array([0.35, 0.28, o1[2]])  # far from every pose below
    side = GRIPPER_HALF_XY_OPEN[0] + 0.5 * cfg.obstacle_size[0]
    side_held = GRIPPER_HALF_XY_HOLDING[0] + 0.5 * cfg.obstacle_size[0]
    cases = [  # (gripper centre goal, holding, expected continuation)
        ((ox, oy, top + FINGERTIP_BELOW_CENTRE), False, 0.5),
        ((ox, oy, top + FINGERTIP_BELOW_CENTRE + 0.01), False, 1.0),
        ((ox, oy, top + FINGERTIP_BELOW_CENTRE - 0.01), False, 0.0),
        ((ox - side, oy, top - 0.03), False, 0.5),
        ((ox - side - 0.01, oy, top - 0.03), False, 1.0),
        ((ox - side + 0.01, oy, top - 0.03), False, 0.0),
        ((ox - side_held, oy, top - 0.03), True, 0.5),
        ((ox, oy, top + 0.5 * cfg.object_size + 0.01), True, 0.5),  # the held cube's bottom on the top
    ]
    rows = []
    for goal, holding, _ in cases:
        q, ok = ik_tcp(np.asarray(goal), None, np.asarray(HOME_Q))
        g = gripper_centre(q)
        assert ok and np.linalg.norm(g - goal) < 1e-4
        b = g - np.array([0.0, 0.0, 0.01]) if holding else np.array([0.3, -0.2, cfg.target_z])
        rows.append(np.concatenate([q, g, b, [0.1, -0.5, 0.02], o1, o2]))
    obs = torch.as_tensor(np.array(rows))
    zero = torch.zeros((len(rows), 6), dtype=torch.float64)
    nxt, r, cont = task.lookahead_model_contact(obs, zero)
    np.testing.assert_allclose(cont.numpy(), [c for *_, c in cases], atol=1e-2)
    nxt0, r0 = task.lookahead_model(obs, zero)
    assert torch.equal(nxt, nxt0)
    np.testing.assert_allclose(r.numpy(), r0.numpy() - cfg.e3 * (1.0 - cont.numpy()), rtol=1e-12)
    # a cell whose table (and so target and obstacles) sits 1 cm higher: the same edges
    lift = torch.zeros(obs.shape[1], dtype=obs.dtype)
    lift[[8, 11, 14, 17, 20]] = 0.01
    raised = obs + lift
    raised[:, :6] = torch.as_tensor(np.array([ik_tcp(row[6:9], None, row[:6])[0] for row in raised.numpy()]))
    np.testing.assert_allclose(task.lookahead_model_contact(raised, zero)[2].numpy(), cont.numpy(), atol=2e-2)
    _, r15, c15 = task.lookahead_model_contact(obs[:, :15], zero)
    np.testing.assert_allclose(c15.numpy(), 1.0, atol=1e-6)  # 15-D: the table only, far below
    assert torch.equal(r15, r0)  # Eq. (26): no collision term
    # the action gradient of the reward at the side-touching pose (steep edge: relative check)
    o = obs[3:4]
    a = torch.full((1, 6), 0.05, dtype=torch.float64, requires_grad=True)
    grad = _assert_reward_gradient_is_central_differences(task.lookahead_model_contact, o, a, 1e-7, rel=1e-4, abs_=1e-4)
    assert float(grad.abs().max()) > 1.0


def test_camera_gripper_corrects_the_kinematics_by_the_last_sighting() -> None:
    """``task.CameraGripper``: the kinematics alone before a sighting; a sighting pairs with the
    joint state nearest its stamp (within the tolerance) and the gripper centre is then
    ``fk(q) + (seen - fk(q_sighting))``; a sighting with no joint state near it keeps the
    previous correction. Reference: a linear map as ``fk`` (the arithmetic written out)."""
    import numpy as np

    from ur5_sim_bridge.envs.task import CameraGripper

    A = np.arange(18.0).reshape(3, 6) / 10.0

    def fk(q: np.ndarray) -> np.ndarray:
        return A @ q

    cam = CameraGripper(fk, tolerance_ns=5)
    q10, q20, q30 = np.full(6, 0.1), np.full(6, 0.2), np.full(6, 0.3)
    cam.add_joints(10, q10)
    cam.add_joints(20, q20)
    np.testing.assert_allclose(cam.gripper(q20), fk(q20))  # nothing seen yet: the kinematics
    assert not cam.sighting(np.zeros(3), 100) and not cam.seen  # no joint state within 5 ns of 100
    seen = np.array([1.0, 2.0, 3.0])
    assert cam.sighting(seen, 11) and cam.seen  # nearest: 10
    np.testing.assert_allclose(cam.gripper(q20), fk(q20) + seen - fk(q10))
    cam.add_joints(30, q30)
    np.testing.assert_allclose(cam.gripper(q30), fk(q30) + seen - fk(q10))  # hidden: moves with q
    assert not cam.sighting(seen + 1.0, 200)
    np.testing.assert_allclose(cam.gripper(q30), fk(q30) + seen - fk(q10))  # unpaired: kept
    assert cam.sighting(seen + 1.0, 29)
    np.testing.assert_allclose(cam.gripper(q30), seen + 1.0)  # seen with the state: itself
    cam.forget_correction()
    np.testing.assert_allclose(cam.gripper(q30), fk(q30))
    with pytest.raises(ValueError, match="tolerance_ns"):
        CameraGripper(fk, tolerance_ns=-1)


def test_marker_visible_is_the_pinhole_view_of_its_corners() -> None:
    """``task.marker_visible``: facing the camera and inside the image: seen; turned past the
    view angle, behind the camera, or a corner outside the image: not. Reference: a camera at
    the origin looking along +z with K of f = 500 px, 640 x 480 (a corner's pixel by hand)."""
    import math

    import numpy as np

    from ur5_sim_bridge.envs.task import marker_visible

    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    cam = np.eye(4)

    def marker(x: float, y: float, z: float, tilt: float = 0.0) -> np.ndarray:
        T = np.eye(4)  # face towards the camera (marker z = -camera z), tilted about x
        c, s = math.cos(tilt), math.sin(tilt)
        T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        T[:3, 3] = (x, y, z)
        return T

    assert marker_visible(marker(0, 0, 0.5), cam, K, 640, 480, 0.03)
    assert marker_visible(marker(0, 0, 0.5, math.radians(60)), cam, K, 640, 480, 0.03)
    assert not marker_visible(marker(0, 0, 0.5, math.radians(80)), cam, K, 640, 480, 0.03)
    assert not marker_visible(marker(0, 0, -0.5), cam, K, 640, 480, 0.03)
    # the right edge: u = 320 + 500 (x + 0.015) / 0.5 must stay <= 639
    x_edge = (639 - 320) * 0.5 / 500 - 0.015
    assert marker_visible(marker(x_edge - 1e-4, 0, 0.5), cam, K, 640, 480, 0.03)
    assert not marker_visible(marker(x_edge + 1e-3, 0, 0.5), cam, K, 640, 480, 0.03)
