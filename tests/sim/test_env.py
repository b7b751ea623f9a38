"""Gymnasium API, determinism, action validation, collisions, lock-step bridge API."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ur5_sim_bridge.envs import (
    GRASP_ID,
    GRASP_OBSTACLES_ID,
    EnvConfig,
    ScriptedExpert,
    UR5GraspEnv,
    task,
)
from ur5_sim_bridge.envs.kinematics import HOME_Q, gripper_centre, ik_tcp, tool_down_rotation

INFO_KEYS = {"dist_object_gripper", "dist_object_target", "grasped", "success", "collision"}


@pytest.mark.parametrize("env_id, dim", [(GRASP_ID, 15), (GRASP_OBSTACLES_ID, 21)])
def test_gymnasium_env_checker(env_id: str, dim: int) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    try:
        assert env.observation_space.shape == (dim,)
        assert env.action_space.shape == (6,)
        check_env(env.unwrapped)
    finally:
        env.close()


def rollout(env: UR5GraspEnv, seed: int, actions: np.ndarray) -> list[tuple]:
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            break
    return out


def assert_same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b):
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        assert {k: i1[k] for k in INFO_KEYS} == {k: i2[k] for k in INFO_KEYS}


@pytest.mark.parametrize("fixture", ["grasp_env", "obstacle_env"])
def test_same_seed_same_trajectory_regardless_of_history(fixture: str, request) -> None:  # type: ignore[no-untyped-def]
    env = request.getfixturevalue(fixture)
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (20, 6)).astype(np.float32)
    first = rollout(env, 11, actions)
    rollout(env, 12, rng.uniform(-1, 1, (20, 6)).astype(np.float32))  # another episode in between
    expert = ScriptedExpert(env.cfg, obstacles=env.obstacles)
    obs, info = env.reset(seed=13)
    for _ in range(20):  # and a full pick-and-place with grasp and release
        obs, *_, info = env.step(expert.act(obs, info))
    assert_same(first, rollout(env, 11, actions))


def test_seeds_change_layout_within_regions(grasp_env: UR5GraspEnv, obstacle_env: UR5GraspEnv) -> None:
    cfg = grasp_env.cfg
    layouts = set()
    for seed in range(30):
        obs, _ = grasp_env.reset(seed=seed)
        b, y = obs[9:12], obs[12:15]
        (x0, x1), (y0, y1) = cfg.object_region
        assert x0 <= b[0] <= x1 and y0 <= b[1] <= y1
        assert np.linalg.norm(b[:2] - y[:2]) >= cfg.min_object_target_distance - 1e-6
        layouts.add(tuple(np.round(b, 4)))
        obs, _ = obstacle_env.reset(seed=seed)
        b, y, o1, o2 = obs[9:12], obs[12:15], obs[15:18], obs[18:21]
        for o in (o1, o2):
            assert min(np.linalg.norm(o[:2] - b[:2]), np.linalg.norm(o[:2] - y[:2])) >= cfg.obstacle_clearance - 1e-6
        assert np.linalg.norm(o1[:2] - o2[:2]) >= cfg.obstacle_clearance - 1e-6
        assert np.linalg.norm(b[:2] - y[:2]) >= cfg.obstacle_min_object_target_distance - 1e-6
    assert len(layouts) == 30


def test_reset_options_pin_positions(obstacle_env: UR5GraspEnv) -> None:
    obs, _ = obstacle_env.reset(seed=0, options={"object": [0.4, 0.0], "target": [0.55, 0.2],
                                                  "obstacles": [[0.47, 0.1], [0.6, -0.05]]})
    np.testing.assert_allclose(obs[9:11], [0.4, 0.0], atol=1e-6)
    np.testing.assert_allclose(obs[12:14], [0.55, 0.2], atol=1e-6)
    np.testing.assert_allclose(obs[15:17], [0.47, 0.1], atol=1e-6)
    with pytest.raises(ValueError, match="unknown reset option"):
        obstacle_env.reset(options={"cube": [0.4, 0.0]})


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]), "NaN"),
        (np.array([0.0, 0.0, np.inf, 0.0, 0.0, 0.0]), "NaN or inf"),
        (np.zeros(5), "shape"),
        (np.zeros((2, 6)), "shape"),
        (np.zeros(7), "shape"),
    ],
)
def test_bad_actions_raise(grasp_env: UR5GraspEnv, action: np.ndarray, message: str) -> None:
    grasp_env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        grasp_env.step(action)
    with pytest.raises(ValueError, match=message.replace("action", "joint target")):
        grasp_env.set_joint_targets(action)


def test_step_before_reset_raises() -> None:
    env = UR5GraspEnv()
    try:
        with pytest.raises(RuntimeError, match="reset"):
            env.step(np.zeros(6))
    finally:
        env.close()


def test_action_scale_and_clipping(grasp_env: UR5GraspEnv) -> None:
    obs, _ = grasp_env.reset(seed=0)
    a = np.array([1.0, -0.5, 0.5, 0.0, 3.0, -1.0], dtype=np.float32)  # 3.0 is clipped to 1
    obs2, *_ = grasp_env.step(a)
    expected = np.clip(a, -1, 1) * grasp_env.cfg.max_joint_step
    np.testing.assert_allclose(obs2[:6] - obs[:6], expected, atol=2e-3)


def test_observation_contents_and_bounds(obstacle_env: UR5GraspEnv) -> None:
    obs, info = obstacle_env.reset(seed=4)
    assert obstacle_env.observation_space.contains(obs)
    assert INFO_KEYS <= set(info)
    np.testing.assert_allclose(obs[:6], HOME_Q, atol=1e-6)
    np.testing.assert_allclose(obs[6:9], gripper_centre(obs[:6].astype(np.float64)), atol=1e-5)
    pos, quat = obstacle_env.object_pose()
    np.testing.assert_allclose(obs[9:12], pos, atol=1e-6)
    assert quat.shape == (4,)
    state = obstacle_env.task_state()
    np.testing.assert_allclose(obs[12:15], state.target, atol=1e-6)
    np.testing.assert_allclose(obs[15:21], state.obstacles.reshape(6), atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, r, term, trunc, info = obstacle_env.step(rng.uniform(-1, 1, 6))
        assert obstacle_env.observation_space.contains(obs)
        if term:
            break


def test_reward_matches_task_function(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=2)
    for a in (np.zeros(6), np.full(6, 0.3), np.array([0.5, 0.2, 0.0, -0.3, 0.0, 0.1])):
        obs, r, term, trunc, info = grasp_env.step(a)
        b, _ = grasp_env.object_pose()
        g = grasp_env.gripper_centre()
        y = grasp_env.task_state().target
        assert r == pytest.approx(task.reward(b, g, y, info["collision"], grasp_env.cfg), rel=1e-9)
        # and by hand from the reported distances (Eq. 26, truncation at 2 cm)
        hand = 10 / max(info["dist_object_gripper"], 0.02) + 10 / max(info["dist_object_target"], 0.02)
        assert r == pytest.approx(hand, rel=1e-9)


def test_truncated_after_20_steps(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=1)
    for k in range(1, 21):
        obs, r, term, trunc, info = grasp_env.step(np.zeros(6))
        assert not term
        assert trunc == (k == 20)
    assert grasp_env.task_state().steps == 20


@pytest.mark.parametrize("legacy", [False, True])
def test_table_collision_terminates(grasp_env: UR5GraspEnv, legacy: bool) -> None:
    """A table contact ends the episode; without obstacles the reward stays Eq. (26) (no
    e3) unless ``e3_without_obstacles``."""
    env = UR5GraspEnv(EnvConfig(e3_without_obstacles=True)) if legacy else grasp_env
    try:
        env.reset(seed=0)
        lower = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # shoulder lift: arm swings down to the table
        for _ in range(20):
            obs, r, term, trunc, info = env.step(lower)
            if term:
                break
        assert term and info["collision"] and env.task_state().collision
        hand = 10 / max(info["dist_object_gripper"], 0.02) + 10 / max(info["dist_object_target"], 0.02)
        assert r == pytest.approx(hand - (1000 if legacy else 0), rel=1e-9)
    finally:
        if legacy:
            env.close()


def test_obstacle_collision_terminates(obstacle_env: UR5GraspEnv) -> None:
    g0 = gripper_centre(HOME_Q)
    # Obstacle 1 under one finger (the fingers close along base x at the home yaw).
    obstacle_env.reset(seed=0, options={"object": [0.40, -0.02], "target": [0.58, 0.25],
                                        "obstacles": [[g0[0] + 0.04, g0[1]], [0.6, -0.05]]})
    rot = tool_down_rotation(-np.pi / 2)
    goal, ok = ik_tcp([g0[0], g0[1], 0.03], rot, HOME_Q)  # straight down
    assert ok
    for _ in range(20):
        obs, r, term, trunc, info = obstacle_env.set_joint_targets(goal)
        if term:
            break
    assert term and info["collision"]
    hand = 10 / max(info["dist_object_gripper"], 0.02) + 10 / max(info["dist_object_target"], 0.02)
    assert r == pytest.approx(hand - 1000, rel=1e-9)  # Eq. (27)
    # It hit the 7 cm obstacle, not the table: the fingertips are still well above the table.
    assert obstacle_env.gripper_centre()[2] > obstacle_env.cfg.obstacle_size[2]
    scene = obstacle_env._scene
    assert scene.client.getContactPoints(bodyA=scene.robot, bodyB=scene.obstacles[0])


def test_set_joint_targets_clamps_step_and_limits(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=0)
    q0 = grasp_env.joint_positions()
    far = q0 + np.array([1.0, -1.0, 0.5, 0.0, 0.05, -2.0])
    obs, *_ = grasp_env.set_joint_targets(far)
    step = grasp_env.cfg.max_joint_step
    np.testing.assert_allclose(grasp_env.joint_positions() - q0, np.clip(far - q0, -step, step), atol=2e-3)
    grasp_env.reset(seed=0)
    q = grasp_env.joint_positions()
    q[2] = np.pi - 0.05
    grasp_env._scene.set_arm_positions(q)  # teleport next to the elbow limit
    grasp_env.set_joint_targets(q + np.array([0, 0, 1.0, 0, 0, 0]))
    assert grasp_env.joint_positions()[2] <= np.pi + 1e-3


def test_rendering_only_on_demand(grasp_env: UR5GraspEnv, monkeypatch: pytest.MonkeyPatch) -> None:
    grasp_env.reset(seed=0)

    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("rendered inside step()")

    monkeypatch.setattr(grasp_env._scene, "render", boom)
    for _ in range(3):
        grasp_env.step(np.zeros(6))


def test_render_in_step_when_asked() -> None:
    env = UR5GraspEnv(EnvConfig(render_in_step=True, camera_width=64, camera_height=48))
    try:
        env.reset(seed=0)
        *_, info = env.step(np.zeros(6))
        assert info["rgbd"].rgb.shape == (48, 64, 3)
    finally:
        env.close()


def test_config_from_yaml_path(tmp_path: Path) -> None:
    path = tmp_path / "env.yaml"
    path.write_text("max_episode_steps: 5\n")
    env = UR5GraspEnv(path)
    try:
        env.reset(seed=0)
        for _ in range(5):
            *_, trunc, _info = env.step(np.zeros(6))
        assert trunc
    finally:
        env.close()


def test_envs_package_does_not_import_ros() -> None:
    src = Path(__file__).resolve().parents[2] / "src" / "ur5_sim_bridge"
    code = ("import sys, ur5_sim_bridge.envs\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'sensor_msgs', 'std_msgs')]\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == ""


def test_make_with_a_config_mapping() -> None:
    """``gymnasium.make(id, config={...})`` (what a YAML bench task passes) builds the same
    validated EnvConfig; an unknown or bad field is an error naming it."""
    env = gym.make(GRASP_ID, config={"e3_without_obstacles": True, "e3": 500.0})
    try:
        cfg = env.unwrapped.cfg  # type: ignore[attr-defined]
        assert cfg == EnvConfig(e3_without_obstacles=True, e3=500.0)
    finally:
        env.close()
    with pytest.raises(ValueError, match="e3_typo"):
        UR5GraspEnv({"e3_typo": 1.0})
    with pytest.raises(ValueError, match="e3"):
        UR5GraspEnv({"e3": -1.0})


def test_registered_ids_carry_the_episode_limit_and_the_module_form() -> None:

    from ur5_sim_bridge.envs import GRASP_ID, GRASP_OBSTACLES_ID, MAX_EPISODE_STEPS

    assert MAX_EPISODE_STEPS == 20
    for env_id in (GRASP_ID, GRASP_OBSTACLES_ID):
        assert gym.spec(env_id).max_episode_steps == 20
    # gymnasium's "module:id" form imports the package in a fresh interpreter
    code = ("import gymnasium as gym; e = gym.make('ur5_sim_bridge.envs:klsac/UR5Grasp-v0'); "
            "print(e.spec.max_episode_steps, e.observation_space.shape)")
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-1500:]
    assert out.stdout.strip().splitlines()[-1] == "20 (15,)"


def test_obstacle_contacts_are_told_apart_from_table_contacts() -> None:
    """Driving the gripper down onto an obstacle box ends the episode with
    ``obstacle_collision``; driving it onto the bare table does not set it."""
    from ur5_sim_bridge.envs.kinematics import fk_tcp, ik_tcp

    for obstacles in (True, False):
        env = UR5GraspEnv(obstacles=obstacles)
        obs, info = env.reset(seed=3)
        assert info["obstacle_collision"] is False
        q = env.joint_positions()
        rot = fk_tcp(q)[:3, :3]
        goal = obs[15:18].astype(float) if obstacles else np.array([0.30, -0.25, 0.0])
        goal = goal + np.array([0.0, 0.0, -0.2])  # below the box top / the table top
        q_goal, _ = ik_tcp(goal, rot, q)
        for _ in range(env.cfg.max_episode_steps):
            obs, _r, terminated, truncated, info = env.step(np.clip((q_goal - env.joint_positions()) / 0.12, -1, 1))
            if terminated or truncated:
                break
        assert terminated and info["collision"], obstacles
        assert info["obstacle_collision"] is obstacles
        env.close()


def test_progress_reward_mode_pays_what_the_task_function_says() -> None:
    """The env's reward in reward_mode progress equals task.progress_reward of the
    distances it reports before and after each step (an independent recomputation)."""
    from dataclasses import replace

    from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert, UR5GraspEnv
    from ur5_sim_bridge.envs.task import progress_reward

    cfg = replace(EnvConfig(), reward_mode="progress")
    env = UR5GraspEnv(cfg)
    try:
        obs, info = env.reset(seed=3)
        expert = ScriptedExpert(env.cfg)
        expert.reset()
        placed = False
        for _ in range(20):
            prev = info
            obs, r, te, tr, info = env.step(expert.act(obs, info))
            want = progress_reward(prev["dist_object_gripper"], prev["dist_object_target"],
                                   info["dist_object_gripper"], info["dist_object_target"],
                                   info["grasped"] and not prev.get("grasped", False), info["success"], False, cfg)
            assert r == pytest.approx(want, abs=1e-9)
            placed = placed or info["success"]
            if te or tr:
                break
        assert placed
    finally:
        env.close()


def test_lookahead_obstacle_edge_against_the_simulated_contact(obstacle_env: UR5GraspEnv) -> None:
    """``task.lookahead_model_contact``'s obstacle edge against pybullet's contacts: the
    gripper (teleported through the IK, pointing down at the home yaw, fingertips below the
    obstacle top) moves toward an obstacle along base x, the axis the open fingers span.
    From either side the first simulated finger contact lies within 3 mm of the model's 0.5
    edge. The model is the open fingers' outer hull: along y and from above the open fingers
    straddle the 5 cm box, so the sim has no contact where the model has one (conservative,
    as the expert's sweep check that uses the same hull)."""
    import torch

    ox, oy = 0.50, 0.05
    obs0, _ = obstacle_env.reset(seed=0, options={"object": [0.36, -0.05], "target": [0.58, 0.25],
                                                  "obstacles": [[ox, oy], [0.36, 0.27]]})
    scene, cfg = obstacle_env._scene, obstacle_env.cfg
    top = cfg.table_top_z + cfg.obstacle_size[2]
    rot = tool_down_rotation(-np.pi / 2)

    def sweep(goals: list[np.ndarray]) -> tuple[int | None, int | None]:
        q = np.asarray(HOME_Q)
        first_hit = first_edge = None
        for i, goal in enumerate(goals):
            q, ok = ik_tcp(goal, rot, q)
            assert ok
            scene.set_arm_positions(q)
            scene.client.performCollisionDetection()
            state = np.concatenate([q, gripper_centre(q), obs0[9:]])[None]
            _, _, c = task.lookahead_model_contact(torch.as_tensor(state), torch.zeros((1, 6), dtype=torch.float64))
            if first_hit is None and scene.obstacle_contact():
                first_hit = i
            if first_edge is None and float(c[0]) < 0.5:
                first_edge = i
        return first_hit, first_edge

    step = 0.001
    for sign in (1.0, -1.0):
        hit, edge = sweep([np.array([ox + sign * d, oy, top - 0.03]) for d in np.arange(0.11, 0.05, -step)])
        assert hit is not None and edge is not None and abs(hit - edge) * step <= 0.003, (sign, hit, edge)
    for goals in ([np.array([ox, oy - d, top - 0.03]) for d in np.arange(0.08, 0.02, -0.002)],
                  [np.array([ox, oy, top + z]) for z in np.arange(0.04, 0.0, -0.002)]):
        hit, edge = sweep(goals)
        assert hit is None and edge is not None  # conservative: the fingers pass either side
