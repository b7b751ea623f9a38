"""Environment construction for the benchmark (same episode limit for every algorithm)."""

from __future__ import annotations

import importlib
from collections.abc import Sequence

import gymnasium as gym

from klsac_bench.config import TaskSpec
from klsac_bench.errors import BenchConfigError

__all__ = ["import_env_modules", "make_task_env"]


def import_env_modules(modules: Sequence[str]) -> None:
    """Import the modules that register the env ids (e.g. ``ur5_sim_bridge.envs``)."""
    for name in modules:
        importlib.import_module(name)


def make_task_env(task: TaskSpec, episode_steps: int, env_imports: Sequence[str] = ()) -> gym.Env:
    """``gymnasium.make(task.env_id)`` with a ``TimeLimit`` of exactly ``episode_steps``.

    ``max_episode_steps`` replaces whatever limit the registration declares, so all
    algorithms see the same 20-step episodes (truncation, not termination, at the limit).
    The UR5 envs also truncate internally at ``cfg.max_episode_steps`` (20 by default);
    a smaller internal limit than ``episode_steps`` is an error.

    Raises:
        BenchConfigError: the env's own episode limit is below ``episode_steps``.
    """
    import_env_modules(env_imports)
    env = gym.make(task.env_id, max_episode_steps=episode_steps, **task.kwargs)
    inner = getattr(getattr(env.unwrapped, "cfg", None), "max_episode_steps", None)
    if isinstance(inner, int) and inner < episode_steps:
        env.close()
        raise BenchConfigError(
            f"episode_steps: {task.env_id} ends episodes itself after {inner} steps "
            f"(its config.max_episode_steps) < {episode_steps}; pass a matching env config "
            "in the task's kwargs")
    return env
