"""Algorithm adapters: one object per run that trains, checkpoints, restores and acts.

Every adapter implements :class:`Adapter`; the runner never looks inside. Adapters:

* :class:`~klsac_bench.sb3_adapter.SB3Adapter` (SAC, TD3, DDPG, high-UTD SAC),
* :class:`~klsac_bench.klsac_adapter.KLSACAdapter` (ours),
* :class:`ReferenceAdapter` (uniform-random and scripted-expert reference rows).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from klsac_bench.config import AlgoSpec
from klsac_bench.context import RunContext

__all__ = [
    "Adapter",
    "EnvFactory",
    "EpisodicPolicy",
    "ReferenceAdapter",
    "StatelessPolicy",
    "resolve_expert",
    "run_episodes",
]

EnvFactory = Callable[[], gym.Env]


class EpisodicPolicy(Protocol):
    """A policy for rollouts: ``reset()`` at every episode start, then ``act(obs, info)``
    with the ``info`` of the previous step (of ``reset`` for the first action)."""

    def reset(self) -> None: ...

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray: ...


class StatelessPolicy:
    """:class:`EpisodicPolicy` around a plain ``obs -> action`` function."""

    def __init__(self, fn: Callable[[np.ndarray], Any]) -> None:
        self.fn = fn

    def reset(self) -> None:
        return None

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(self.fn(obs))


class Adapter(ABC):
    """One algorithm instance bound to one run (task, seed)."""

    def __init__(self, spec: AlgoSpec, make_env: EnvFactory, seed: int, max_steps: int) -> None:
        self.spec = spec
        self.make_env = make_env
        self.seed = seed
        self.max_steps = max_steps  # upper bound on env steps of the whole run

    @abstractmethod
    def learn(self, ctx: RunContext) -> None:
        """Train until ``ctx.finished``, reporting episodes and committing checkpoints."""

    @abstractmethod
    def save(self, directory: Path) -> None:
        """Write everything needed to resume training into ``directory`` (exists, empty)."""

    @abstractmethod
    def load(self, directory: Path, ctx: RunContext) -> None:
        """Restore the state written by :meth:`save` (before :meth:`learn` continues)."""

    @abstractmethod
    def policy(self, env: gym.Env, deterministic: bool = True) -> EpisodicPolicy:
        """The current policy, for evaluation episodes on ``env``."""

    def describe(self) -> dict[str, Any]:
        """Hyperparameters actually used (recorded in the run log)."""
        return {"kind": self.spec.kind, "kwargs": self.spec.kwargs}

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release environments."""


def run_episodes(
    env: gym.Env,
    policy: EpisodicPolicy,
    ctx: RunContext,
    on_step: Callable[[np.ndarray, np.ndarray, float, np.ndarray, bool, bool, dict[str, Any]], None]
    | None = None,
    on_episode_end: Callable[[], None] | None = None,
) -> None:
    """Generic gymnasium loop until ``ctx.finished``: records every episode in ``ctx``.

    ``on_step(obs, action, reward, next_obs, terminated, truncated, info)`` is called after
    every env step (learning agents store/update there); ``on_episode_end`` after each
    episode is recorded (the place to commit a checkpoint when ``ctx.checkpoint_due()``).
    """
    seed: int | None = ctx.first_reset_seed()
    while not ctx.finished:
        obs, info = env.reset(seed=seed)
        seed = None  # later resets continue the env's RNG
        policy.reset()
        ret, length, collision = 0.0, 0, False
        terminated = truncated = False
        while not (terminated or truncated):
            action = policy.act(obs, info)
            next_obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            length += 1
            collision = collision or bool(info.get("collision", False))
            if on_step is not None:
                on_step(obs, action, float(reward), next_obs, terminated, truncated, info)
            obs = next_obs
        ctx.episode_done(ret, length, info, truncated=truncated and not terminated,
                         collision_seen=collision)
        if on_episode_end is not None:
            on_episode_end()


def resolve_expert(env: gym.Env) -> EpisodicPolicy:
    """The scripted expert of ``env``.

    ``ur5_sim_bridge.envs.ScriptedExpert`` for the UR5 envs (it needs the env config and
    the previous step's ``info``); otherwise an ``expert_action(obs)`` attribute anywhere
    in the wrapper chain (the dev envs).

    Raises:
        LookupError: if no expert is available for this env.
    """
    base = env.unwrapped
    cfg = getattr(base, "cfg", None)
    if cfg is not None and hasattr(base, "obstacles"):
        try:
            envs_mod = importlib.import_module("ur5_sim_bridge.envs")
        except ImportError:
            envs_mod = None
        expert_cls = getattr(envs_mod, "ScriptedExpert", None)
        if expert_cls is not None:
            return _ExpertPolicy(expert_cls(cfg, obstacles=bool(base.obstacles)))
    try:
        fn = env.get_wrapper_attr("expert_action")
    except AttributeError:
        fn = None
    if callable(fn):
        return StatelessPolicy(fn)
    raise LookupError(f"no scripted expert found for {type(base).__name__}")


class _ExpertPolicy:
    """``ScriptedExpert`` (``reset()``, ``act(obs, info)``) as an :class:`EpisodicPolicy`."""

    def __init__(self, expert: Any) -> None:
        self.expert = expert

    def reset(self) -> None:
        self.expert.reset()

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(self.expert.act(obs, dict(info)))


class ReferenceAdapter(Adapter):
    """Stationary reference policy: ``random`` (uniform actions) or ``expert`` (scripted).

    Nothing is learnt; "training" episodes are just rollouts of the fixed policy, so the
    log has the same format as the learners' and resumes the same way.
    """

    def __init__(self, spec: AlgoSpec, make_env: EnvFactory, seed: int, max_steps: int) -> None:
        super().__init__(spec, make_env, seed, max_steps)
        self.env = make_env()
        self.env.action_space.seed(seed)
        self._act = self.policy(self.env)

    def learn(self, ctx: RunContext) -> None:
        def commit_if_due() -> None:
            if ctx.checkpoint_due():
                ctx.commit(self.save)

        run_episodes(self.env, self._act, ctx, on_episode_end=commit_if_due)

    def save(self, directory: Path) -> None:
        (directory / "policy.txt").write_text(self.spec.kind + "\n")

    def load(self, directory: Path, ctx: RunContext) -> None:
        self.env.action_space.seed(ctx.first_reset_seed())

    def policy(self, env: gym.Env, deterministic: bool = True) -> EpisodicPolicy:
        if self.spec.kind == "random":
            space = env.action_space
            space.seed(self.seed)
            return StatelessPolicy(lambda obs: space.sample())
        return resolve_expert(env)

    def close(self) -> None:
        self.env.close()
