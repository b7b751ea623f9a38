"""KLSAC (ours): :class:`klsac_core.agent.KLSAC` trained by :func:`klsac_core.training.train`.

Hyperparameters: ``KLSACConfig`` defaults (Table 2 of the paper where legible), optionally
a ``config_file`` (YAML with a top-level ``klsac`` key, e.g. ``config/klsac.yaml``), then
the remaining ``AlgoSpec.kwargs`` merged section by section (``{agent: {warmup_steps: 40}}``).

The episode loop is the library's own ``training.train``; a thin wrapper records the last
``info`` and any collision of each episode so that the log has exactly the same fields and
definitions as the SB3 runs (final-step ``success`` and distances). The agent's atomic
checkpoint (``KLSAC.save``) goes into ``<ckpt>/agent``; the per-update scalars
(``training.update_scalars``) into TensorBoard event files in ``<run>/tensorboard/``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from klsac_bench.adapters import Adapter, EnvFactory, EpisodicPolicy, StatelessPolicy
from klsac_bench.config import AlgoSpec
from klsac_bench.context import RunContext
from klsac_core.agent import KLSAC
from klsac_core.config import KLSACConfig, config_to_dict, load_config, with_overrides
from klsac_core.eventlog import ScalarEventWriter
from klsac_core.training import EpisodeStats, scale_action, train, update_scalars

__all__ = ["KLSACAdapter", "find_demonstrator", "klsac_config_from_kwargs"]


def klsac_config_from_kwargs(kwargs: Mapping[str, Any]) -> KLSACConfig:
    """``KLSACConfig`` from an ``AlgoSpec.kwargs`` mapping (see module docstring).

    Raises:
        ValueError: unknown section/key or bad value (message names the dotted field).
    """
    kw = dict(kwargs)
    path = kw.pop("config_file", None)
    base = load_config(path) if path else KLSACConfig()
    return with_overrides(base, kw)


def find_demonstrator(env: gym.Env) -> Any:
    """``make_demonstrator(env)`` of the env's own module or the nearest package above it
    (``ur5_sim_bridge.envs.make_demonstrator`` for the UR5 envs), as ``klsac train`` finds it.

    Raises:
        ValueError: the config asks for demonstrations and no module offers a demonstrator.
    """
    import importlib

    module = type(env.unwrapped).__module__
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        factory = getattr(importlib.import_module(".".join(parts[:n])), "make_demonstrator", None)
        if callable(factory):
            return factory(env)
    raise ValueError(f"agent.demo_episodes: the config asks for demonstrations, but {module} and its packages "
                     "define no make_demonstrator(env)")


class _EpisodeInfo(gym.Wrapper):
    """Keeps the last step's ``info`` and whether a collision happened this episode."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.last_info: dict[str, Any] = {}
        self.collision = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.last_info, self.collision = dict(info), False
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, r, term, trunc, info = self.env.step(action)
        self.last_info = dict(info)
        self.collision = self.collision or bool(info.get("collision", False))
        return obs, r, term, trunc, info


class KLSACAdapter(Adapter):
    """KLSAC on one env instance."""

    def __init__(self, spec: AlgoSpec, make_env: EnvFactory, seed: int, max_steps: int) -> None:
        super().__init__(spec, make_env, seed, max_steps)
        self.config = klsac_config_from_kwargs(spec.kwargs)
        self.env = _EpisodeInfo(make_env())
        self.agent = KLSAC(self.env.observation_space, self.env.action_space, self.config,
                           seed=seed)

    def learn(self, ctx: RunContext) -> None:
        if ctx.finished:
            return

        def on_episode(st: EpisodeStats) -> bool:
            ctx.episode_done(st.episode_return, st.length, self.env.last_info,
                             truncated=st.truncated and not st.terminated,
                             collision_seen=self.env.collision)
            if ctx.checkpoint_due():
                ctx.commit(self.save)
            return not ctx.finished

        demonstrator = None
        if self.config.agent.demo_episodes > 0 and self.agent.demo_episodes == 0:
            demonstrator = find_demonstrator(self.env)
        # per-update scalars (TensorBoard, step = env steps), as ``klsac train`` writes them
        with ScalarEventWriter(ctx.run_dir / "tensorboard") as events:
            train(self.env, self.agent, ctx.remaining, callback=on_episode,
                  seed=ctx.first_reset_seed(), demonstrator=demonstrator,
                  update_callback=lambda st: events.add(st.env_steps, update_scalars(st)))

    def save(self, directory: Path) -> None:
        self.agent.save(directory / "agent")

    def load(self, directory: Path, ctx: RunContext) -> None:
        self.agent = KLSAC.load(directory / "agent")

    def policy(self, env: gym.Env, deterministic: bool = True) -> EpisodicPolicy:
        agent = self.agent
        space = env.action_space
        assert isinstance(space, gym.spaces.Box)

        def act(obs: np.ndarray) -> np.ndarray:
            return scale_action(agent.predict(obs, deterministic=deterministic), space)

        return StatelessPolicy(act)

    def describe(self) -> dict[str, Any]:
        import klsac_core

        return {"kind": "klsac", "hyperparameters": config_to_dict(self.config),
                "overrides": self.spec.kwargs,
                "klsac_core": getattr(klsac_core, "__version__", "unknown")}

    def close(self) -> None:
        self.env.close()
