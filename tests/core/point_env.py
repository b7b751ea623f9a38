"""A small continuous point-reaching task used by the learning tests and the benchmark.

A point in the unit square moves by ``0.15 * action`` per step towards a random goal.
Like the UR5 grasp reward (``e1 / d``) the reward is positive and peaks at the goal:
``exp(-3 d)``; episodes are truncated after 20 steps (time limit, not termination),
mirroring the UR5 envs' 20-step episodes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class PointReachEnv(gym.Env):
    """2-D point reaching: obs ``(x, y, gx, gy)`` in ``[-1, 1]^4``, action ``Box(-1, 1, (2,))``."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, max_steps: int = 20, step_size: float = 0.15, success_radius: float = 0.1) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self.max_steps, self.step_size, self.success_radius = max_steps, step_size, success_radius
        self._pos = np.zeros(2)
        self._goal = np.zeros(2)
        self._t = 0

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._pos, self._goal])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-0.9, 0.9, size=2)
        self._goal = self.np_random.uniform(-0.9, 0.9, size=2)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._pos = np.clip(self._pos + self.step_size * a, -1.0, 1.0)
        self._t += 1
        dist = float(np.linalg.norm(self._pos - self._goal))
        truncated = self._t >= self.max_steps
        info = {"success": dist < self.success_radius, "dist_goal": dist}
        return self._obs(), float(np.exp(-3.0 * dist)), False, truncated, info


class LineController:
    """Closed-form expert of the point task: a full step towards the goal,
    ``(g - p) / step_size`` clipped to [-1, 1] (a ``klsac_core.training.Demonstrator``)."""

    def __init__(self, step_size: float = 0.15) -> None:
        self.step_size = step_size
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> np.ndarray:
        return np.clip((obs[2:4] - obs[0:2]) / self.step_size, -1.0, 1.0)


def make_demonstrator(env: Any) -> LineController:
    """The demonstrator the ``klsac train`` CLI finds in an ``--env-module``."""
    return LineController(getattr(env, "unwrapped", env).step_size)


ENV_ID = "klsac_test/PointReach-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point=PointReachEnv)


def predicted_goal_offset(obs: Any, action: Any) -> Any:
    """Kernel input map of the point task (``kernel.input_map: point_env:predicted_goal_offset``):
    where the action takes the point, relative to the goal (torch, differentiable)."""
    import torch

    return obs[:, :2] + 0.15 * torch.clamp(action, -1.0, 1.0) - obs[:, 2:4]


def lookahead_model(obs: Any, action: Any) -> Any:
    """The point task's exact one-step model (``actor.lookahead: point_env:lookahead_model``):
    ``(next_obs, reward)`` of :meth:`PointReachEnv.step`, in torch (differentiable)."""
    import torch

    pos = torch.clamp(obs[:, :2] + 0.15 * torch.clamp(action, -1.0, 1.0), -1.0, 1.0)
    nxt = torch.cat([pos, obs[:, 2:4]], dim=-1)
    return nxt, torch.exp(-3.0 * torch.linalg.norm(pos - obs[:, 2:4], dim=-1))


def lookahead_model_ending(obs: Any, action: Any) -> Any:
    """:func:`lookahead_model` with a continuation probability of 0: every step ends."""
    import torch

    nxt, r = lookahead_model(obs, action)
    return nxt, r, torch.zeros_like(r)
