"""A cheap stand-in task for developing and testing the harness without pybullet.

``klsac_bench/PendulumGraspDev-v0`` is gymnasium's ``Pendulum-v1`` with the info keys of
the UR5 grasping envs (``dist_object_gripper``, ``dist_object_target``, ``success``,
``grasped``, ``collision``); ``klsac_bench/PendulumGraspObstaclesDev-v0`` also terminates
with a penalty ("collision") when the pendulum spins too fast, so termination (as opposed
to time-limit truncation) is exercised. The "object" is the pendulum tip ``(cos, sin)``,
observation slots ``OBJECT_OBS_SLICE``; it is not a grasping task, only plumbing.

Importing this module registers both ids (it is listed in ``env_imports`` of the tiny
config); ``expert_action`` is a PD controller used as the "scripted expert" of these envs.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

__all__ = [
    "DEV_GRASP_ID",
    "DEV_OBSTACLES_ID",
    "OBJECT_OBS_SLICE",
    "PendulumGraspDev",
    "expert_action",
]

DEV_GRASP_ID = "klsac_bench/PendulumGraspDev-v0"
DEV_OBSTACLES_ID = "klsac_bench/PendulumGraspObstaclesDev-v0"
#: observation slots holding the "object position" (the transfer wrapper replaces them)
OBJECT_OBS_SLICE = slice(0, 2)
_SUCCESS_ANGLE = 0.3  # rad
_COLLISION_SPEED = 6.0  # rad/s
_COLLISION_PENALTY = 10.0


class PendulumGraspDev(gym.Wrapper):
    """``Pendulum-v1`` with UR5-grasp-style info keys (see module docstring).

    Args:
        env: a ``Pendulum-v1`` instance.
        obstacles: terminate with ``collision`` and a penalty above ``_COLLISION_SPEED``.
    """

    object_obs_slice = OBJECT_OBS_SLICE

    def __init__(self, env: gym.Env, obstacles: bool = False) -> None:
        super().__init__(env)
        self.obstacles = obstacles

    def _info(self, obs: np.ndarray, collision: bool) -> dict[str, Any]:
        theta = float(np.arctan2(obs[1], obs[0]))
        dist = abs(theta) / np.pi  # 0 upright .. 1 hanging
        return {
            "dist_object_gripper": dist,
            "dist_object_target": abs(float(obs[2])) / 8.0,
            "success": bool(abs(theta) < _SUCCESS_ANGLE),
            "grasped": bool(abs(theta) < 2 * _SUCCESS_ANGLE),
            "collision": collision,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, **self._info(obs, False)}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        collision = self.obstacles and abs(float(obs[2])) > _COLLISION_SPEED
        r = float(reward)
        if collision:
            terminated = True
            r -= _COLLISION_PENALTY
        return obs, r, terminated, truncated, {**info, **self._info(obs, collision)}

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        """The scripted expert of this env (see :func:`expert_action`)."""
        return expert_action(obs)

    def object_position(self) -> np.ndarray:
        """Ground-truth "object position" (the tip), as the transfer wrapper expects."""
        th = float(self.env.unwrapped.state[0])  # type: ignore[attr-defined]
        return np.array([np.cos(th), np.sin(th)], dtype=np.float32)


def expert_action(obs: np.ndarray) -> np.ndarray:
    """PD "scripted expert" of the dev envs (swings up partially, holds upright)."""
    theta = float(np.arctan2(obs[1], obs[0]))
    return np.clip(np.array([-10.0 * theta - 1.0 * float(obs[2])], dtype=np.float32), -2.0, 2.0)


def _make(obstacles: bool, **kwargs: Any) -> gym.Env:
    return PendulumGraspDev(gym.make("Pendulum-v1", **kwargs).unwrapped, obstacles=obstacles)


def _register() -> None:
    for env_id, obstacles in ((DEV_GRASP_ID, False), (DEV_OBSTACLES_ID, True)):
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=_make,  # type: ignore[arg-type]
                kwargs={"obstacles": obstacles},
                max_episode_steps=20,
            )


_register()
