"""Friction grasp, release at the target and the scripted expert's success rates."""

from __future__ import annotations

import numpy as np
import pytest

from ur5_sim_bridge.envs import ScriptedExpert, UR5GraspEnv

# The benchmark runs 100 episodes per task; the test uses fewer (issue: >= 95 % / >= 85 %).
N_EPISODES = 25


def run_expert(env: UR5GraspEnv, seed: int) -> tuple[dict, list[dict], list[np.ndarray]]:
    expert = ScriptedExpert(env.cfg, obstacles=env.obstacles)
    obs, info = env.reset(seed=seed)
    infos, actions = [info], []
    for _ in range(env.cfg.max_episode_steps):
        a = expert.act(obs, info)
        actions.append(a)
        obs, r, term, trunc, info = env.step(a)
        infos.append(info)
        if term or trunc:
            break
    return info, infos, actions


@pytest.mark.parametrize("fixture, min_rate", [("grasp_env", 0.95), ("obstacle_env", 0.85)])
def test_expert_success_rate(fixture: str, min_rate: float, request) -> None:  # type: ignore[no-untyped-def]
    env = request.getfixturevalue(fixture)
    successes = 0
    for seed in range(1000, 1000 + N_EPISODES):
        final, infos, actions = run_expert(env, seed)
        successes += bool(final["success"])
        assert not any(i["collision"] for i in infos)
        assert all(np.max(np.abs(a)) <= 1.0 + 1e-6 for a in actions)
    assert successes / N_EPISODES >= min_rate


def test_cube_is_carried_by_friction(grasp_env: UR5GraspEnv) -> None:
    env = grasp_env
    scene = env._scene
    expert = ScriptedExpert(env.cfg)
    obs, info = env.reset(seed=5)
    z_rest = env.cfg.target_z
    carried = False
    for _ in range(20):
        obs, r, term, trunc, info = env.step(expert.act(obs, info))
        # The only constraint in the world is the finger gear: no attach constraint.
        assert scene.client.getNumConstraints() == 1
        if info["grasped"]:
            left, right = scene.client.getJointStates(scene.robot, [scene.left_finger, scene.right_finger])
            assert left[0] == pytest.approx(right[0], abs=1e-3)  # symmetric fingers
            assert env.gripper_opening() == pytest.approx(env.cfg.object_size, abs=3e-3)
            b, _ = env.object_pose()
            if b[2] > z_rest + 0.03:
                carried = True
                np.testing.assert_allclose(b, env.gripper_centre(), atol=0.02)
    assert carried
    assert info["released"] and info["success"] and not info["grasped"]
    b, _ = env.object_pose()
    assert b[2] == pytest.approx(z_rest, abs=2e-3)  # resting on the table at the target


def test_no_grasp_outside_radius(grasp_env: UR5GraspEnv) -> None:
    obs, _ = grasp_env.reset(seed=0)
    for _ in range(5):
        obs, r, term, trunc, info = grasp_env.step(np.zeros(6))
    assert not info["grasped"]
    assert grasp_env.gripper_opening() == pytest.approx(grasp_env.cfg.gripper_open_width, abs=1e-3)


def test_observe_held_object_is_the_cells_estimate() -> None:
    """``EnvConfig.observe_held_object``: while grasped the state's cube is the gripper
    centre plus the offset of the cube's position before the close (what policy_node
    estimates on a cell with the marker hidden), fixed while held; otherwise, and by
    default, the true cube position. Same actions, same seed: only the state differs."""
    from ur5_sim_bridge.envs.config import EnvConfig

    def episode(flag: bool) -> tuple[list[np.ndarray], list[np.ndarray], list[bool]]:
        env = UR5GraspEnv(config=EnvConfig(observe_held_object=flag))
        obs, info = env.reset(seed=7)
        seen, true, held = [obs[6:12].astype(np.float64)], [np.array(env.object_pose()[0], dtype=np.float64)], [False]
        for _ in range(len(actions)):
            obs, _, term, trunc, info = env.step(actions[len(seen) - 1])
            seen.append(obs[6:12].astype(np.float64))
            true.append(np.array(env.object_pose()[0], dtype=np.float64))
            held.append(bool(info["grasped"]))
            if term or trunc:
                break
        env.close()
        return seen, true, held

    env = UR5GraspEnv()  # the expert's actions of the default run, replayed with the flag
    _, _, actions = run_expert(env, 7)
    env.close()
    seen0, true0, held0 = episode(False)
    seen1, true1, held1 = episode(True)
    assert held0 == held1 and any(held1) and not held1[-1]  # grasped, then released at the target
    np.testing.assert_allclose(np.array(true0), np.array(true1), atol=1e-9)  # the same physics
    first = held1.index(True)
    for k, h in enumerate(held1):
        b0, b1, g = seen0[k][3:], seen1[k][3:], seen1[k][:3]
        np.testing.assert_allclose(b0, true0[k], atol=1e-6)  # default: the true position
        if not h:
            np.testing.assert_allclose(b1, true1[k], atol=1e-6)
        else:  # the offset of the last position before the close, kept while held
            np.testing.assert_allclose(b1 - g, seen1[first][3:] - seen1[first][:3], atol=1e-6)
    # before the close the cube rests where the previous state saw it (the fingers have not
    # touched it): the estimate starts from that position
    np.testing.assert_allclose(seen1[first][3:], true1[first - 1], atol=2e-3)
