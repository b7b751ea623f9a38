"""EnvConfig.gripper_control "external": the gripper moves only on UR5GraspEnv.command_gripper
(what sim_node gripper_mode io drives from the UR driver's set_io service)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from ur5_sim_bridge.envs import EnvConfig, UR5GraspEnv
from ur5_sim_bridge.envs.kinematics import fk_tcp, ik_tcp

CUBE, TARGET = [0.45, 0.10], [0.45, -0.05]


@pytest.fixture(scope="module")
def env() -> Iterator[UR5GraspEnv]:
    e = UR5GraspEnv(EnvConfig(gripper_control="external"))
    yield e
    e.close()


def _go(env: UR5GraspEnv, tcp: np.ndarray, steps: int = 30) -> dict:
    """Drive the gripper centre to ``tcp`` (tool down, home yaw) by absolute joint targets."""
    goal, _ = ik_tcp(tcp, fk_tcp(env.cfg.home_q)[:3, :3], env.joint_positions())
    info: dict = {}
    for _ in range(steps):
        *_, info = env.set_joint_targets(goal)
        if np.max(np.abs(env.joint_positions() - goal)) < 1e-3:
            break
    return info


def test_gripper_control_is_validated_and_auto_by_default() -> None:
    assert EnvConfig().gripper_control == "auto"  # the paper's tasks, bit for bit (tests/sim/test_env.py)
    with pytest.raises(ValueError, match="gripper_control"):
        EnvConfig(gripper_control="io")


def test_auto_env_refuses_commands(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=0)
    with pytest.raises(RuntimeError, match="external"):
        grasp_env.command_gripper(True)


def test_command_gripper_near_the_cube_grasps_it_and_opening_releases_it(env: UR5GraspEnv) -> None:
    env.reset(seed=0, options={"object": CUBE, "target": TARGET})
    b, _ = env.object_pose()
    info = _go(env, b + [0.0, 0.0, 0.06])
    info = _go(env, b)
    # within grasp_radius, but nothing closes by itself
    assert info["dist_object_gripper"] <= env.cfg.grasp_radius
    assert not info["grasped"] and not env.gripper_closed
    assert env.gripper_opening() == pytest.approx(env.cfg.gripper_open_width, abs=1e-3)
    steps = env.task_state().steps
    assert env.command_gripper(True) is True
    assert env.task_state().grasped and env.task_state().steps == steps  # no control step taken
    assert env.gripper_opening() == pytest.approx(env.cfg.object_size, abs=3e-3)  # on the cube
    assert env.command_gripper(True) is True  # closing a closed gripper changes nothing
    info = _go(env, b + [0.0, 0.0, 0.06])  # lift: the friction grasp carries the cube
    assert info["grasped"] and env.object_pose()[0][2] > env.cfg.target_z + 0.04
    info = _go(env, env.task_state().target + [0.0, 0.0, 0.005])
    assert info["grasped"] and not info["released"]  # at the target, still held: no auto release
    assert env.command_gripper(False) is False
    state = env.task_state()
    assert state.released and state.success and not state.grasped and not env.gripper_closed
    info = _go(env, env.task_state().target + [0.0, 0.0, 0.06])
    assert info["success"] and not info["collision"]  # the cube stays at the target


def test_command_gripper_far_from_the_cube_closes_on_nothing(env: UR5GraspEnv) -> None:
    env.reset(seed=0, options={"object": CUBE, "target": TARGET})
    assert env.command_gripper(True) is False  # at home, 0.3 m above the table
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert env.gripper_closed and not info["grasped"] and not terminated
    assert env.gripper_opening() < 0.5 * env.cfg.object_size  # closing past where a cube would stop it
    assert env.command_gripper(False) is False and not env.task_state().released
    env.step(np.zeros(6))
    assert env.gripper_opening() > env.cfg.object_size + 0.03  # opening (wider than the cube)
