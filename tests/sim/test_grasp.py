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
