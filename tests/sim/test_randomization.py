"""Domain randomisation (issue 17): every perturbation changes what it claims, measured in
pybullet or against the unperturbed env; the same seed gives the same perturbation; off by
default leaves the env bit-identical."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert, UR5GraspEnv
from ur5_sim_bridge.envs.kinematics import gripper_centre
from ur5_sim_bridge.envs.randomization import RandomizationConfig, RandomizedEnv, preset


def _episode(env, seed: int, steps: int = 12) -> list:  # type: ignore[no-untyped-def]
    obs, info = env.reset(seed=seed)
    expert = ScriptedExpert(EnvConfig())
    out = [obs]
    for _ in range(steps):
        obs, r, te, tr, info = env.step(expert.act(obs, info))
        out += [obs, r, te, tr, info["dist_object_gripper"], info["dist_object_target"], info["grasped"]]
        if te or tr:
            break
    return out


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))


def test_off_by_default_is_bit_identical() -> None:
    assert not RandomizationConfig().enabled and preset("cell").enabled
    bare, wrapped = UR5GraspEnv(), RandomizedEnv(UR5GraspEnv(), RandomizationConfig(), seed=1)
    try:
        for seed in (3, 4):
            assert _same(_episode(bare, seed), _episode(wrapped, seed))
    finally:
        bare.close()
        wrapped.close()


def _physics(env):  # type: ignore[no-untyped-def]
    sc = env.unwrapped._scene
    c = sc.client
    dyn = c.getDynamicsInfo(sc.cube, -1)
    extents = c.getCollisionShapeData(sc.cube, -1)[0][3]  # a box: its full extents
    table_top = c.getAABB(sc.table)[1][2]
    return dyn[0], dyn[1], extents[0], table_top


@pytest.mark.parametrize("field, value", [
    ("object_mass_scale", (0.5, 2.0)), ("object_friction_scale", (0.5, 1.5)),
    ("object_size_scale", (0.9, 1.1)), ("table_height_offset", (-0.01, 0.01)),
])
def test_physical_perturbations_are_what_pybullet_simulates(field: str, value: tuple) -> None:
    nominal = EnvConfig()
    env = RandomizedEnv(UR5GraspEnv(), dataclasses.replace(RandomizationConfig(), **{field: value}), seed=0)
    try:
        seen = []
        for seed in range(6):
            _, info = env.reset(seed=seed)
            d = info["randomization"]
            mass, friction, size, top = _physics(env)
            assert mass == pytest.approx(d["object_mass"]) and friction == pytest.approx(d["object_friction"])
            assert size == pytest.approx(round(d["object_size"], 4), abs=1e-9)
            assert top == pytest.approx(nominal.table_top_z + d["table_height_offset"], abs=1e-6)
            for _ in range(30):  # the cube rests on the (shifted) table: its centre at top + size / 2
                env.unwrapped._scene.step()
            z = env.unwrapped.object_pose()[0][2]
            assert z == pytest.approx(top + size / 2, abs=1.5e-3)
            drawn = {"object_mass_scale": d["object_mass"] / nominal.object_mass,
                     "object_friction_scale": d["object_friction"] / nominal.object_friction,
                     "object_size_scale": d["object_size"] / nominal.object_size,
                     "table_height_offset": d["table_height_offset"]}
            for k, v in drawn.items():
                lo, hi = value if k == field else ((0.0, 0.0) if k == "table_height_offset" else (1.0, 1.0))
                assert lo - 1e-12 <= v <= hi + 1e-12, k
            seen.append(drawn[field])
        assert len(set(np.round(seen, 9))) == 6  # a new draw every episode
    finally:
        env.close()


def test_joint_offset_is_what_the_policy_sees() -> None:
    env = RandomizedEnv(UR5GraspEnv(), RandomizationConfig(joint_offset=0.01), seed=0)
    try:
        obs, info = env.reset(seed=2)
        off = np.asarray(info["randomization"]["joint_offset"])
        assert np.all(np.abs(off) <= 0.01) and np.any(np.abs(off) > 1e-3)
        for _ in range(3):
            q = env.unwrapped.joint_positions()
            np.testing.assert_allclose(obs[:6], q + off, atol=1e-6)
            np.testing.assert_allclose(obs[6:9], gripper_centre(q + off), atol=1e-6)
            obs, *_ = env.step(np.full(6, 0.3))
    finally:
        env.close()


def test_actuation_latency_lags_each_command_by_its_substeps() -> None:
    """A command k physics steps late: the previous command's line finishes first and the
    new one, from the previous target, ends k steps into the next control step (reference:
    the interpolation written here; the arm tracks its targets within ~1e-3 rad)."""
    cfg = EnvConfig()
    late = RandomizedEnv(UR5GraspEnv(), RandomizationConfig(action_latency=(0.0125, 0.0125)), seed=0)
    try:
        _, info = late.reset(seed=5)
        k, n = 3, cfg.substeps
        assert info["randomization"]["latency_substeps"] == k
        home = late.unwrapped.joint_positions()
        a1, a2 = np.array([0.5, -0.4, 0.3, 0.2, -0.5, 0.4]), np.array([0.3, 0.5, -0.2, -0.3, 0.2, 0.1])
        t1 = home + a1 * cfg.max_joint_step
        late.step(a1)
        q1 = late.unwrapped.joint_positions()
        np.testing.assert_allclose(q1, home + (n - k) / n * (t1 - home), atol=2e-3)  # k steps short of t1
        t2 = q1 + a2 * cfg.max_joint_step  # the policy adds to what it measures
        late.step(a2)
        np.testing.assert_allclose(late.unwrapped.joint_positions(), t1 + (n - k) / n * (t2 - t1), atol=2e-3)
    finally:
        late.close()


def test_object_observation_noise_and_bias() -> None:
    cfg = RandomizationConfig(object_position_noise=0.004, object_position_bias=0.003)
    env = RandomizedEnv(UR5GraspEnv(), cfg, seed=0)
    try:
        biases, errors = [], []
        for seed in range(4):
            obs, info = env.reset(seed=seed)
            bias = np.asarray(info["randomization"]["object_position_bias"])
            biases.append(bias)
            for _ in range(40):
                errors.append(obs[9:12] - env.unwrapped.object_pose()[0] - bias)
                obs, *_ = env.step(np.zeros(6))
        e = np.asarray(errors)
        assert np.abs(e.mean(axis=0)).max() < 0.0012  # zero-mean jitter around the episode's bias
        assert e.std() == pytest.approx(0.004, rel=0.15)
        assert len({tuple(np.round(b, 9)) for b in biases}) == 4 and np.abs(np.asarray(biases)).max() < 0.015
    finally:
        env.close()


def test_same_seed_same_perturbation() -> None:
    a, b = (RandomizedEnv(UR5GraspEnv(), preset("cell"), seed=s) for s in (0, 99))
    try:
        for seed in (7, 8):
            ra, rb = _episode(a, seed), _episode(b, seed)
            assert _same(ra, rb)  # the generator is re-seeded from the reset seed
        assert not _same(_episode(a, 7), _episode(a, 8))
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("data, field", [
    ({"object_mass_scale": [2.0, 1.0]}, "object_mass_scale"), ({"joint_offset": -1}, "joint_offset"),
    ({"action_latency": [0.0, 0.1]}, "action_latency"), ({"table_height_offset": [0, 0.2]}, "table_height_offset"),
    ({"object_position_noise": 1.0}, "object_position_noise"), ({"cube_colour": 1}, "cube_colour"),
    ({"camera_pose_error": [0.1, 0.0]}, "camera_pose_error"), ({"camera_pose_error": [0.0]}, "camera_pose_error"),
])
def test_bad_config_names_the_field(data: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RandomizationConfig.from_dict(data)


def test_privileged_expert_sees_the_true_state() -> None:
    from ur5_sim_bridge.envs.randomization import PrivilegedExpert

    seen: list = []

    class Recorder:
        def reset(self) -> None:
            seen.clear()

        def act(self, obs, info=None):  # type: ignore[no-untyped-def]
            seen.append(np.asarray(obs).copy())
            return np.full(6, 0.2)

    cfg = RandomizationConfig(joint_offset=0.01, object_position_noise=0.004, object_position_bias=0.003)
    env, bare = RandomizedEnv(UR5GraspEnv(), cfg, seed=0), UR5GraspEnv()
    try:
        expert = PrivilegedExpert(Recorder())
        expert.reset()
        obs, info = env.reset(seed=4)
        ref, _ = bare.reset(seed=4)
        refs = [ref]
        for _ in range(3):
            a = expert.act(obs, info)
            obs, _r, _te, _tr, info = env.step(a)
            refs.append(bare.step(a)[0])
        expert.act(obs, info)
        for got, want in zip(seen, refs, strict=True):
            np.testing.assert_array_equal(got, want)  # the unperturbed state, not what the policy sees
        assert not np.array_equal(obs, refs[-1])
    finally:
        env.close()
        bare.close()


def test_camera_delta_is_the_rigid_motion_pybullet_builds() -> None:
    """Rodrigues' formula against pybullet's axis-angle quaternion -> matrix."""
    import pybullet as pb

    from ur5_sim_bridge.envs.randomization import camera_delta_transform

    rng = np.random.default_rng(0)
    for _ in range(5):
        d = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.3, 3)])
        theta = float(np.linalg.norm(d[3:]))
        q = pb.getQuaternionFromAxisAngle((d[3:] / theta).tolist(), theta)
        T = camera_delta_transform(d)
        np.testing.assert_allclose(T[:3, :3], np.reshape(pb.getMatrixFromQuaternion(q), (3, 3)), atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], d[:3])
    np.testing.assert_array_equal(camera_delta_transform(np.zeros(6)), np.eye(4))


def test_camera_preset_keeps_every_other_draw_of_the_seed() -> None:
    """``cell_camera`` = ``cell`` with the camera error in place of the bias: for a seed the
    world (physics, latency, joint offset) is the one ``cell`` draws, so the tables compare."""
    from ur5_sim_bridge.envs.randomization import draw_episode, episode_rng

    nominal = EnvConfig()
    for seed in (1_000_000, 1_000_001, 17):
        a = draw_episode(preset("cell"), nominal, episode_rng(seed))
        b = draw_episode(preset("cell_camera"), nominal, episode_rng(seed))
        assert dataclasses.replace(b.physics, camera_delta=a.physics.camera_delta) == a.physics
        np.testing.assert_array_equal(a.joint_offset, b.joint_offset)
        assert not any(a.physics.camera_delta) and np.linalg.norm(b.physics.camera_delta) > 0
        np.testing.assert_array_equal(b.object_position_bias, np.zeros(3))


def test_observe_last_action_appends_the_executed_increment() -> None:
    """``EnvConfig.observe_last_action``: the state ends with the previous increment in action
    units (zero after a reset, clipped, the executed one at a joint limit), in the plain env
    and through ``RandomizedEnv``; the lookahead variant predicts it as the action."""
    import torch

    from ur5_sim_bridge.envs.kinematics import JOINT_UPPER
    from ur5_sim_bridge.envs.task import (
        lookahead_model_contact,
        lookahead_model_contact_last_action,
    )

    cfg = dataclasses.replace(EnvConfig(), observe_last_action=True)
    env = UR5GraspEnv(cfg)
    wrapped = RandomizedEnv(UR5GraspEnv(cfg), preset("cell"))
    try:
        obs, _ = env.reset(seed=3)
        assert obs.shape == (21,) and env.observation_space.shape == (21,)
        np.testing.assert_array_equal(obs[15:], np.zeros(6))
        a = np.array([0.5, -0.25, 2.0, 0.0, -1.0, 0.1])
        obs, *_ = env.step(a)
        np.testing.assert_allclose(obs[15:], np.clip(a, -1, 1), atol=1e-6)
        # at a joint limit the executed increment is what is left to the limit
        q = env.joint_positions()
        env._scene.set_arm_positions(np.minimum(q + [0, 0, 0, 0, 0, 2 * np.pi], JOINT_UPPER - [0, 0, 0, 0, 0, 0.01]))
        q = env.joint_positions()
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 1.0]))
        assert obs[20] == pytest.approx((min(JOINT_UPPER[5], q[5] + cfg.max_joint_step) - q[5]) / cfg.max_joint_step,
                                        abs=1e-5)
        assert obs[20] < 0.2
        obs, _ = env.reset(seed=4)
        np.testing.assert_array_equal(obs[15:], np.zeros(6))
        wobs, info = wrapped.reset(seed=5)
        assert wobs.shape == (21,) and info["true_obs"].shape == (21,)
        wobs, *_ = wrapped.step(a)
        np.testing.assert_allclose(wobs[15:], np.clip(a, -1, 1), atol=1e-6)
    finally:
        env.close()
        wrapped.close()
    s = torch.tensor(obs[None], dtype=torch.float64)
    act = torch.tensor([[0.3, -2.0, 0.1, 0.0, 0.5, -0.5]], dtype=torch.float64)
    nxt, r, c = lookahead_model_contact_last_action(s, act)
    ref, r_ref, c_ref = lookahead_model_contact(s[:, :15], act)
    torch.testing.assert_close(nxt[:, :15], ref)
    torch.testing.assert_close(nxt[:, 15:], torch.clamp(act, -1, 1))
    torch.testing.assert_close((r, c), (r_ref, c_ref))


def test_the_expert_solves_the_task_with_the_last_action_observed() -> None:
    cfg = dataclasses.replace(EnvConfig(), observe_last_action=True)
    env = UR5GraspEnv(cfg)
    try:
        obs, info = env.reset(seed=11)
        expert = ScriptedExpert(cfg)
        done = False
        while not done:
            obs, _, te, tr, info = env.step(expert.act(obs, info))
            done = te or tr
        assert info["success"]
    finally:
        env.close()


def test_action_reference_setpoint_adds_to_the_previous_target() -> None:
    """``EnvConfig.action_reference``: "measured" adds the increment to the measured joints,
    so under k substeps of latency a full-speed motion settles at n / (n + k) of its speed
    (each step loses the unexecuted part of the last: x = 1 - (k / n) x); "setpoint" adds it
    to the previous target, t2 = t1 + a * step, and keeps the full speed. The set-point is
    bounded to twice the step around the measured joints (no wind-up)."""
    cfg = EnvConfig()
    k, n, step = 4, cfg.substeps, cfg.max_joint_step
    speeds = {}
    for mode in ("measured", "setpoint"):
        env = RandomizedEnv(UR5GraspEnv(dataclasses.replace(cfg, action_reference=mode)),
                            RandomizationConfig(action_latency=(k * cfg.physics_time_step,) * 2), seed=0)
        try:
            _, info = env.reset(seed=5)
            assert info["randomization"]["latency_substeps"] == k
            a = np.array([1.0, 0, 0, 0, 0, 0])
            q = [env.unwrapped.joint_positions()[0]]
            targets = []
            for _ in range(10):
                env.step(a)
                q.append(env.unwrapped.joint_positions()[0])
                targets.append(env.unwrapped._last_target[0])
            speeds[mode] = (q[-1] - q[-2]) / step
            if mode == "setpoint":  # the targets advance by exactly one step each
                np.testing.assert_allclose(np.diff(targets), step, atol=1e-12)
        finally:
            env.close()
    assert speeds["measured"] == pytest.approx(n / (n + k), abs=0.02)
    assert speeds["setpoint"] == pytest.approx(1.0, abs=0.02)
    # wind-up: a set-point far ahead of the measured arm is pulled back to 2 steps from it
    env = UR5GraspEnv(dataclasses.replace(cfg, action_reference="setpoint"))
    try:
        env.reset(seed=5)
        q0 = env.joint_positions()
        env._last_target = q0 + 5 * step  # as if the arm had been blocked for five steps
        env.step(np.ones(6))
        np.testing.assert_allclose(env._last_target, q0 + 2 * step, atol=1e-12)
    finally:
        env.close()
    with pytest.raises(ValueError, match="action_reference"):
        EnvConfig(action_reference="commanded")


def test_observe_setpoint_state_moves_by_exactly_the_commanded_increments() -> None:
    """``EnvConfig.observe_setpoint``: under actuation latency and a joint offset the state's
    joints are home + offset + the sum of the commanded increments (what a node that sent
    them knows), the gripper centre is their forward kinematics, while the measured arm
    lags behind; without ``action_reference: setpoint`` the config is refused."""
    cfg = dataclasses.replace(EnvConfig(), action_reference="setpoint", observe_setpoint=True)
    k, step = 4, cfg.max_joint_step
    env = RandomizedEnv(UR5GraspEnv(cfg), RandomizationConfig(
        action_latency=(k * cfg.physics_time_step,) * 2, joint_offset=0.01), seed=0)
    rng = np.random.default_rng(3)
    try:
        obs, info = env.reset(seed=7)
        offset = np.asarray(info["randomization"]["joint_offset"])
        expected = np.asarray(cfg.home_q, dtype=np.float64) + offset
        np.testing.assert_allclose(obs[:6], expected, atol=1e-6)
        lags = []
        for _ in range(8):
            a = rng.uniform(-0.6, 0.6, size=6)
            obs, _, terminated, _, _ = env.step(a)
            assert not terminated
            expected = expected + a * step
            np.testing.assert_allclose(obs[:6], expected, atol=1e-5)
            np.testing.assert_allclose(obs[6:9], gripper_centre(expected), atol=1e-5)
            lags.append(np.max(np.abs(env.unwrapped.joint_positions() + offset - expected)))
        assert max(lags) > 0.1 * step  # the measured arm is not what the state shows
    finally:
        env.close()
    with pytest.raises(ValueError, match="observe_setpoint"):
        EnvConfig(observe_setpoint=True)


def test_set_joint_targets_on_the_setpoint_equals_step() -> None:
    """With ``action_reference: setpoint`` the lock-step API (a node sends its previous
    target + a * step, as policy_node does) runs the same world as ``step(a)``, latency
    included: the target is bounded around the previous target, not the lagging arm."""
    cfg = dataclasses.replace(EnvConfig(), action_reference="setpoint", observe_setpoint=True)
    rnd = RandomizationConfig(action_latency=(4 * cfg.physics_time_step,) * 2)
    actions = np.random.default_rng(4).uniform(-1, 1, size=(8, 6))
    runs = []
    for api in ("step", "targets"):
        env = RandomizedEnv(UR5GraspEnv(cfg), rnd, seed=0)
        try:
            obs, _ = env.reset(seed=9)
            target = np.asarray(cfg.home_q, dtype=np.float64)
            trace = [obs]
            for a in actions:
                if api == "step":
                    obs = env.step(a)[0]
                else:
                    target = target + a * cfg.max_joint_step
                    obs = env.unwrapped.set_joint_targets(target)[0]
                trace.append(obs)
            runs.append(np.array(trace))
        finally:
            env.close()
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-6)


def test_observe_measured_gripper_keeps_the_arm_where_it_is() -> None:
    """``EnvConfig.observe_measured_gripper``: the joints are the set-point, the gripper
    centre the forward kinematics of the measured (offset) joints, so the lag shows between
    them; it needs ``observe_setpoint``."""
    cfg = dataclasses.replace(EnvConfig(), action_reference="setpoint", observe_setpoint=True,
                              observe_measured_gripper=True)
    env = RandomizedEnv(UR5GraspEnv(cfg), RandomizationConfig(
        action_latency=(4 * cfg.physics_time_step,) * 2, joint_offset=0.01), seed=0)
    try:
        _, info = env.reset(seed=7)
        offset = np.asarray(info["randomization"]["joint_offset"])
        target = np.asarray(cfg.home_q, dtype=np.float64) + offset
        gaps = []
        for a in np.random.default_rng(5).uniform(-0.6, 0.6, size=(6, 6)):
            obs = env.step(a)[0]
            target = target + a * cfg.max_joint_step
            np.testing.assert_allclose(obs[:6], target, atol=1e-5)
            measured = gripper_centre(env.unwrapped.joint_positions() + offset)
            np.testing.assert_allclose(obs[6:9], measured, atol=1e-5)
            gaps.append(float(np.linalg.norm(measured - gripper_centre(target))))
        assert max(gaps) > 1e-3  # the measured gripper is not the set-point's
    finally:
        env.close()
    with pytest.raises(ValueError, match="observe_measured_gripper"):
        EnvConfig(action_reference="setpoint", observe_measured_gripper=True)


def _camera_gripper_cfg() -> EnvConfig:
    return dataclasses.replace(EnvConfig(), action_reference="setpoint", observe_setpoint=True,
                               observe_measured_gripper=True, observe_camera_gripper=True)


def _marker_in_view(env) -> bool:  # type: ignore[no-untyped-def]
    from ur5_sim_bridge.envs.kinematics import fk_flange, rpy_transform
    from ur5_sim_bridge.envs.task import marker_visible

    base, cfg = env.unwrapped, env.unwrapped.cfg
    T = fk_flange(base.joint_positions()) @ rpy_transform(cfg.gripper_marker_mount)
    return marker_visible(T, base.camera_pose(), base.camera_intrinsics(), cfg.camera_width, cfg.camera_height,
                          cfg.gripper_marker_size)


def test_observe_camera_gripper_sees_the_gripper_as_the_cube() -> None:
    """``EnvConfig.observe_camera_gripper``: with the gripper's marker in view the state's
    gripper centre is the true one seen through the episode's camera error and bias
    (reference: the forward kinematics of the true joints and the camera-error map), so the
    gripper-to-cube vector carries no joint offset and no bias; before the first sighting
    (out of view at the home pose) it is the kinematics of the measured joints, and while the
    marker is out of view it moves with them by the last sighting's correction."""
    from ur5_sim_bridge.envs.randomization import observed_through_camera_error

    rnd = RandomizationConfig(joint_offset=0.01, object_position_bias=0.005, camera_pose_error=(0.003, 0.004))
    env = RandomizedEnv(UR5GraspEnv(_camera_gripper_cfg()), rnd, seed=0)
    try:
        obs, info = env.reset(seed=4)
        d = info["randomization"]
        offset, bias = np.asarray(d["joint_offset"]), np.asarray(d["object_position_bias"])
        T, delta = env.unwrapped.camera_pose(), d["camera_delta"]
        assert np.abs(offset).max() > 1e-3 and np.abs(bias).max() > 1e-3
        assert not _marker_in_view(env)  # the home pose: the gripper at the image's edge
        np.testing.assert_allclose(obs[6:9], gripper_centre(env.unwrapped.joint_positions() + offset), atol=1e-5)
        expert, kinds, correction = ScriptedExpert(EnvConfig()), set(), None
        for _ in range(12):
            obs, _, te, tr, info = env.step(expert.act(info["true_obs"], info))
            q = env.unwrapped.joint_positions()
            g_true, b_true = gripper_centre(q), np.asarray(env.unwrapped.object_pose()[0])
            if _marker_in_view(env):
                kinds.add("seen")
                seen = observed_through_camera_error(g_true, T, delta) + bias
                np.testing.assert_allclose(obs[6:9], seen, atol=1e-5)
                np.testing.assert_allclose(obs[9:12], observed_through_camera_error(b_true, T, delta) + bias, atol=1e-5)
                # a rigid camera error: the seen vector has the true vector's length
                assert np.linalg.norm(obs[6:9] - obs[9:12]) == pytest.approx(np.linalg.norm(g_true - b_true), abs=1e-5)
                assert np.linalg.norm(obs[6:9] - gripper_centre(q + offset)) > 1e-3  # not the offset kinematics
                correction = seen - gripper_centre(q + offset)
            elif correction is not None:
                kinds.add("hidden after a sighting")
                np.testing.assert_allclose(obs[6:9], gripper_centre(q + offset) + correction, atol=1e-5)
            if te or tr:
                break
        assert "seen" in kinds
    finally:
        env.close()


def test_observe_camera_gripper_noise_is_its_own_draw() -> None:
    """The marker jitter of the gripper is ``object_position_noise`` too, drawn apart from the
    cube's (uncorrelated), around the true gripper centre (the arm held in view)."""
    env = RandomizedEnv(UR5GraspEnv(_camera_gripper_cfg()), RandomizationConfig(object_position_noise=0.004), seed=0)
    try:
        eg, eb = [], []
        for seed in range(3):
            obs, info = env.reset(seed=seed)
            expert = ScriptedExpert(EnvConfig())
            while not _marker_in_view(env):
                obs, *_, info = env.step(expert.act(info["true_obs"], info))
            for _ in range(30):
                obs = env.step(np.zeros(6))[0]
                assert _marker_in_view(env)
                eg.append(obs[6:9] - gripper_centre(env.unwrapped.joint_positions()))
                eb.append(obs[9:12] - env.unwrapped.object_pose()[0])
        g, b = np.asarray(eg).ravel(), np.asarray(eb).ravel()
        assert g.std() == pytest.approx(0.004, rel=0.15) and abs(g.mean()) < 0.001
        assert abs(np.corrcoef(g, b)[0, 1]) < 0.2
    finally:
        env.close()


def test_observe_camera_gripper_nominal_is_the_measured_gripper() -> None:
    """Without randomisation the camera sees the true gripper: the episode is bit-identical
    to the measured-gripper one; the field needs the measured gripper with a set-point state."""
    base = dataclasses.replace(_camera_gripper_cfg(), observe_camera_gripper=False)
    runs = []
    for cfg in (base, _camera_gripper_cfg()):
        env = RandomizedEnv(UR5GraspEnv(cfg), RandomizationConfig(), seed=0)
        try:
            runs.append(_episode(env, seed=3))
        finally:
            env.close()
    assert _same(*runs)
    with pytest.raises(ValueError, match="observe_camera_gripper"):
        EnvConfig(action_reference="setpoint", observe_setpoint=True, observe_camera_gripper=True)
    EnvConfig(observe_camera_gripper=True)  # the measured state: its gripper is the measured one
