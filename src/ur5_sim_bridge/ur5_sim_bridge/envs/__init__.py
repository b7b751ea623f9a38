"""Gymnasium tasks of the KLSAC paper (Lan et al. 2023, Section 4.2) on a pybullet UR5.

Importing this package registers

* ``klsac/UR5Grasp-v0``: grasp the cube and place it on the target (15-D state);
* ``klsac/UR5GraspObstacles-v0``: the same with two box obstacles (21-D state).

Both create ``UR5GraspEnv``; ``gymnasium.make(id, config=EnvConfig(...))`` passes a config.
Nothing here imports ROS.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from .camera import RGBDFrame
from .config import EnvConfig, load_env_config
from .expert import ScriptedExpert
from .grasp_env import TaskState, UR5GraspEnv
from .kinematics import fk_flange, gripper_centre
from .task import build_observation, is_success, observation_bounds, reward

__all__ = [
    "GRASP_ID",
    "GRASP_OBSTACLES_ID",
    "EnvConfig",
    "RGBDFrame",
    "ScriptedExpert",
    "TaskState",
    "UR5GraspEnv",
    "build_observation",
    "fk_flange",
    "gripper_centre",
    "is_success",
    "load_env_config",
    "observation_bounds",
    "reward",
]

GRASP_ID = "klsac/UR5Grasp-v0"
GRASP_OBSTACLES_ID = "klsac/UR5GraspObstacles-v0"

# The episode limit is enforced inside the env (config.max_episode_steps), so no TimeLimit
# wrapper is registered (it would ignore a config with a different limit).
for _id, _obstacles in ((GRASP_ID, False), (GRASP_OBSTACLES_ID, True)):
    if _id not in registry:
        register(
            id=_id,
            entry_point="ur5_sim_bridge.envs.grasp_env:UR5GraspEnv",
            kwargs={"obstacles": _obstacles},
        )
