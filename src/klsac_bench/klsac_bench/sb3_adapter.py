"""stable-baselines3 baselines (SAC, TD3, DDPG and a high update-to-data SAC).

Hyperparameters are SB3's defaults unless ``AlgoSpec.kwargs`` overrides them (the paper,
Section 4.2: "DDPG, TD3 and SAC used the same hyperparameter settings as the
implementation in stable-baselines 3"). Note that SB3's TD3/DDPG default to *no* action
noise (``action_noise=None``); a spec may set ``action_noise: {type: normal, sigma: 0.1}``.

Episodes are logged by :class:`EpisodeLogCallback`, Monitor-like, from the ``rewards``,
``dones`` and ``infos`` of the rollout: ``dones`` is ``terminated or truncated`` and the
``TimeLimit.truncated`` flag that ``DummyVecEnv`` sets tells the two apart (SB3's replay
buffer also uses it, ``handle_timeout_termination=True``, so a time-limit end is not
bootstrapped as terminal).

Checkpoints are committed from ``_on_rollout_end``: by then the step's transition is in the
replay buffer (it is stored *after* ``_on_step``) and no gradient step for it has run, a
consistent state to resume from. The replay buffer is saved compactly (filled rows only,
``.npz``). Reaching the budget raises :class:`_BudgetReached` out of ``learn`` right after
the final commit, so no extra env step is taken.

SB3's own logger writes ``<run>/sb3_log/from_episode_N/progress.csv`` and TensorBoard event
files there (``train/*`` losses every episode), one folder per launch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from klsac_bench.adapters import Adapter, EnvFactory, EpisodicPolicy, StatelessPolicy
from klsac_bench.config import AlgoSpec
from klsac_bench.context import RunContext

__all__ = ["EpisodeLogCallback", "SB3Adapter", "load_replay_buffer", "save_replay_buffer"]

_CLASSES: dict[str, type[OffPolicyAlgorithm]] = {"SAC": SAC, "TD3": TD3, "DDPG": DDPG}
_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


class _BudgetReached(Exception):
    """Internal: stops ``model.learn`` once the episode budget is committed."""


class EpisodeLogCallback(BaseCallback):
    """Monitor-like episode logger + checkpoint committer (see module docstring)."""

    def __init__(self, ctx: RunContext, save: Any) -> None:
        super().__init__(verbose=0)
        self.ctx = ctx
        self._save = save
        self._ret: np.ndarray | None = None
        self._len: np.ndarray | None = None
        self._collision: np.ndarray | None = None

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._ret = np.zeros(n)
        self._len = np.zeros(n, dtype=int)
        self._collision = np.zeros(n, dtype=bool)

    def _on_step(self) -> bool:
        assert self._ret is not None and self._len is not None and self._collision is not None
        rewards = np.asarray(self.locals["rewards"], dtype=float).reshape(-1)
        dones = np.asarray(self.locals["dones"], dtype=bool).reshape(-1)
        infos = self.locals["infos"]
        self._ret += rewards
        self._len += 1
        for i, info in enumerate(infos):
            self._collision[i] |= bool(info.get("collision", False))
        for i in map(int, np.flatnonzero(dones)):
            done_info = infos[i]
            self.ctx.episode_done(
                float(self._ret[i]),
                int(self._len[i]),
                done_info,
                truncated=bool(done_info.get("TimeLimit.truncated", False)),
                collision_seen=bool(self._collision[i]),
            )
            self._ret[i], self._len[i], self._collision[i] = 0.0, 0, False
        return True

    def _on_rollout_end(self) -> None:
        if self.ctx.checkpoint_due():
            self.ctx.commit(self._save)
        if self.ctx.finished:
            raise _BudgetReached


def save_replay_buffer(buffer: ReplayBuffer, path: Path) -> None:
    """Filled rows of an SB3 ``ReplayBuffer`` + ``pos``/``full`` as a compressed ``.npz``."""
    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {k: getattr(buffer, k)[:n] for k in _BUFFER_FIELDS}
    np.savez_compressed(path, pos=buffer.pos, full=buffer.full, **arrays)


def load_replay_buffer(buffer: ReplayBuffer, path: Path) -> None:
    """Inverse of :func:`save_replay_buffer` into a freshly constructed buffer."""
    with np.load(path) as data:
        n = int(data["observations"].shape[0])
        if n > buffer.buffer_size:
            raise ValueError(f"saved buffer has {n} rows > buffer_size {buffer.buffer_size}")
        for k in _BUFFER_FIELDS:
            getattr(buffer, k)[:n] = data[k]
        buffer.pos = int(data["pos"])
        buffer.full = bool(data["full"])


def _build_kwargs(spec: AlgoSpec, action_dim: int) -> dict[str, Any]:
    kwargs = dict(spec.kwargs)
    noise = kwargs.pop("action_noise", None)
    if noise is not None:
        kind = noise.get("type", "normal")
        sigma = float(noise.get("sigma", 0.1)) * np.ones(action_dim)
        mean = np.zeros(action_dim)
        if kind == "normal":
            kwargs["action_noise"] = NormalActionNoise(mean, sigma)
        elif kind == "ou":
            kwargs["action_noise"] = OrnsteinUhlenbeckActionNoise(mean, sigma)
        else:
            raise ValueError(f"algorithms.{spec.name}.kwargs.action_noise.type: {kind!r}")
    return kwargs


class SB3Adapter(Adapter):
    """An SB3 off-policy algorithm on a single ``DummyVecEnv``."""

    def __init__(self, spec: AlgoSpec, make_env: EnvFactory, seed: int, max_steps: int) -> None:
        super().__init__(spec, make_env, seed, max_steps)
        assert spec.sb3_class is not None
        self.cls = _CLASSES[spec.sb3_class]
        self.venv = DummyVecEnv([make_env])
        action_dim = int(np.prod(self.venv.action_space.shape or (1,)))
        self.kwargs = _build_kwargs(spec, action_dim)
        self.model: BaseAlgorithm = self.cls(
            "MlpPolicy", self.venv, seed=seed, device="cpu", verbose=0, **self.kwargs
        )

    @property
    def _off(self) -> OffPolicyAlgorithm:
        assert isinstance(self.model, OffPolicyAlgorithm)
        return self.model

    def learn(self, ctx: RunContext) -> None:
        if ctx.finished:
            return
        callback = EpisodeLogCallback(ctx, self.save)
        # SB3's own logger (train/actor_loss, critic_loss, ent_coef, ...): CSV + TensorBoard,
        # dumped every episode; one folder per launch, so a resumed run overwrites nothing.
        folder = ctx.run_dir / "sb3_log" / f"from_episode_{ctx.log.n_episodes:07d}"
        self.model.set_logger(configure(str(folder), ["csv", "tensorboard"]))
        # Each remaining episode takes at most max_steps / budget steps; the callback stops
        # learn() at the budget, total_timesteps is only a safety bound.
        bound = self.max_steps + 1
        try:
            self.model.learn(
                total_timesteps=bound, callback=callback, log_interval=1,
                reset_num_timesteps=False,
            )
        except _BudgetReached:
            return

    def save(self, directory: Path) -> None:
        self.model.save(directory / "model.zip")
        assert self._off.replay_buffer is not None
        save_replay_buffer(self._off.replay_buffer, directory / "replay_buffer.npz")

    def load(self, directory: Path, ctx: RunContext) -> None:
        self.model = self.cls.load(directory / "model.zip", env=self.venv, device="cpu")
        assert self._off.replay_buffer is not None
        load_replay_buffer(self._off.replay_buffer, directory / "replay_buffer.npz")
        # The saved _last_obs belongs to the old env: force a fresh (seeded) reset.
        self.model._last_obs = None  # type: ignore[assignment]
        self.model.set_random_seed(ctx.first_reset_seed())

    def policy(self, env: gym.Env, deterministic: bool = True) -> EpisodicPolicy:
        model = self.model

        def act(obs: np.ndarray) -> np.ndarray:
            action, _ = model.predict(obs, deterministic=deterministic)
            return np.asarray(action)

        return StatelessPolicy(act)

    def describe(self) -> dict[str, Any]:
        m = self._off
        hp = {
            "class": self.spec.sb3_class,
            "overrides": self.spec.kwargs,
            "learning_rate": m.learning_rate if not callable(m.learning_rate) else "schedule",
            "buffer_size": m.buffer_size,
            "learning_starts": m.learning_starts,
            "batch_size": m.batch_size,
            "tau": m.tau,
            "gamma": m.gamma,
            "train_freq": repr(m.train_freq),
            "gradient_steps": m.gradient_steps,
            "action_noise": repr(m.action_noise),
            "net_arch": repr(m.policy.net_arch) if hasattr(m.policy, "net_arch") else None,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
        }
        return {"kind": "sb3", "hyperparameters": hp}

    def close(self) -> None:
        self.venv.close()
