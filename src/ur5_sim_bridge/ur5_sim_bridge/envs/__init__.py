"""Gymnasium tasks of the KLSAC paper (Lan et al. 2023, Section 4.2) on a pybullet UR5.

Importing this package registers

* ``klsac/UR5Grasp-v0``: grasp the cube and place it on the target (15-D state);
* ``klsac/UR5GraspObstacles-v0``: the same with two box obstacles (21-D state).

Both create ``UR5GraspEnv``; ``gymnasium.make(id, config=EnvConfig(...))`` passes a config
(or a mapping of its fields). They are registered with ``max_episode_steps=20`` (Section
4.1, = ``EnvConfig.max_episode_steps``; the env also truncates by itself at its config's
limit, so a config with another limit needs ``gymnasium.make(id, max_episode_steps=N)``).
Without importing this package first, ``gymnasium.make("ur5_sim_bridge.envs:klsac/UR5Grasp-v0")``
imports it and makes the env (gymnasium's ``module:id`` form).
``make_demonstrator(env)`` returns the scripted expert for an env (the demonstrator that
``klsac_core.training.train`` needs when the config asks for demonstrations).
Nothing here imports ROS.

The task contract (``kinematics``, ``task``: observation, reward, success; ``config``:
``EnvConfig``; ``expert``) is numpy/yaml only. The simulator modules (``grasp_env``,
``scene``, ``camera``: pybullet) load on first use of one of their names
(``UR5GraspEnv``, ``TaskState``, ``RGBDFrame``, ``gymnasium.make``), so the nodes that run
on a robot PC (``policy_node``, ``trainer_node``, ``target_node``, the bag tools) import
this package without loading a physics engine (``tests/test_layering.py`` checks it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

from .config import EnvConfig, load_env_config
from .expert import ScriptedExpert
from .kinematics import fk_flange, gripper_centre
from .task import build_observation, is_success, observation_bounds, reward

if TYPE_CHECKING:
    from .camera import RGBDFrame
    from .grasp_env import TaskState, UR5GraspEnv

#: Names served by the pybullet modules, imported on first access (PEP 562).
_LAZY = {"RGBDFrame": "camera", "TaskState": "grasp_env", "UR5GraspEnv": "grasp_env"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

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
    "make_demonstrator",
    "observation_bounds",
    "reward",
]

GRASP_ID = "klsac/UR5Grasp-v0"
GRASP_OBSTACLES_ID = "klsac/UR5GraspObstacles-v0"

#: Episode limit of the registered ids (Section 4.1; EnvConfig.max_episode_steps).
MAX_EPISODE_STEPS = EnvConfig().max_episode_steps

for _id, _obstacles in ((GRASP_ID, False), (GRASP_OBSTACLES_ID, True)):
    if _id not in registry:
        register(
            id=_id,
            entry_point="ur5_sim_bridge.envs.grasp_env:UR5GraspEnv",
            kwargs={"obstacles": _obstacles},
            max_episode_steps=MAX_EPISODE_STEPS,
        )


def make_demonstrator(env: object) -> ScriptedExpert:
    """The scripted IK expert for ``env`` (a ``UR5GraspEnv``, possibly wrapped): same config,
    same task (with or without obstacles).

    Raises:
        ValueError: ``env`` is not (a wrapper of) a ``UR5GraspEnv``.
    """
    from .grasp_env import UR5GraspEnv

    base = getattr(env, "unwrapped", env)
    if not isinstance(base, UR5GraspEnv):
        raise ValueError(f"env: make_demonstrator needs a UR5GraspEnv, got {type(base).__name__}")
    return ScriptedExpert(base.cfg, obstacles=base.obstacles)
