"""The KLSAC agent (Algorithm 2): ALD kernel dictionary, twin LS²BR critics, SAC actor."""

from __future__ import annotations

import io
import json
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from safetensors.numpy import load as np_load
from safetensors.numpy import save as np_save

from . import __version__
from .actor import SquashedGaussianActor, actor_shapes, entropy_log_prob
from .buffer import ReplayBuffer
from .checkpoint import read_checkpoint, write_checkpoint
from .config import KLSACConfig, config_from_dict, config_to_dict
from .critic import (
    LS2BRAccumulator,
    SolveInfo,
    ema_update,
    fixed_point_terms,
    soft_bellman_residual,
    solve_ridge_system,
    target_terms,
)
from .errors import CheckpointError
from .kernel import ALDDictionary
from .normalization import BoxNormalizer
from .policy import POLICY_FILE, ActorPolicy, policy_state_bytes
from .validation import as_float_array

__all__ = ["KLSAC", "UpdateStats", "novelty_residual"]

_STATE_FILE = "agent.json"
_ARRAYS_FILE = "arrays.safetensors"
_BUFFER_FILE = "buffer.safetensors"
_TORCH_FILE = "optim.pt"
#: Largest phi(c) matrix (bytes) kept between the twin solves of one update (~1 GB; beyond it
#: twin 1 recomputes the kernel).
_PHI_CACHE_BYTES = 1 << 30


def _resolve_callable(spec: str | None, field: str = "kernel.input_map") -> Any:
    """The callable named by the ``"module:callable"`` config value of ``field``
    (``kernel.input_map``, ``actor.lookahead``), or None.

    Raises:
        ValueError: the module or attribute cannot be loaded, or is not callable.
    """
    if spec is None:
        return None
    import importlib

    mod, _, attr = spec.partition(":")
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"{field}: cannot load {spec!r} ({err})") from err
    if not callable(fn):
        raise ValueError(f"{field}: {spec!r} is not callable")
    return fn


@dataclass(frozen=True)
class UpdateStats:
    """Result of one scheduled update (returned by :meth:`KLSAC.observe`).

    Attributes:
        env_steps: environment steps seen so far.
        critic_updates: critic solves so far (per twin).
        critic_solved: whether this update solved the critics (buffer mode solves every
            ``buffer_solve_interval`` updates).
        critic_residual: RMS soft Bellman residual (Eq. 12) of the last solve, averaged
            over the twins, in scaled-reward units.
        critic_method: solver used (``dual``/``primal``/``lstsq``).
        q_mean: mean ``Q1`` on the critic batch (scaled-reward units).
        dictionary_size: number of kernel atoms ``d``.
        atoms_added: atoms added by ALD during this call (build or growth).
        actor_updated: whether the actor took gradient steps.
        actor_loss: ``J_pi`` (Eq. 20) of the last actor step, NaN if not updated.
        alpha_loss: temperature loss of the last step, NaN if not updated or fixed alpha.
        alpha: current entropy temperature.
        entropy: ``-mean log pi`` on the actor batch, NaN if not updated.
        seconds: wall time of the update.
        bc_loss: behaviour-cloning term of the last actor step, NaN if not updated or off.
        q_entropy_ratio: ``mean |min Q| / mean |alpha log pi|`` on the last actor batch
            (how strongly the critic, rather than the entropy bonus, drives the actor),
            NaN if not updated.
    """

    env_steps: int
    critic_updates: int
    critic_solved: bool
    critic_residual: float
    critic_method: str
    q_mean: float
    dictionary_size: int
    atoms_added: int
    actor_updated: bool
    actor_loss: float
    alpha_loss: float
    alpha: float
    entropy: float
    seconds: float
    bc_loss: float = float("nan")
    q_entropy_ratio: float = float("nan")


def _box(space: Any, name: str) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"{name}: must be a 1-D gymnasium.spaces.Box, got {space!r}")
    return space


def novelty_residual(phi: torch.Tensor) -> torch.Tensor:
    """``1 - max_l phi_l^2`` per row of Gaussian features ``phi`` (``(n, d)``): the residual
    of projecting ``phi(c)`` on its nearest atom alone, an upper bound of the ALD residual
    ``psi(c)`` of Eq. (4) (``actor.novelty_weight``). 0 on an atom, -> 1 far from all."""
    return 1.0 - phi.max(dim=-1).values ** 2


class KLSAC:
    """Kernel-based Least-Squares Soft Bellman residual Actor-Critic (Algorithm 2).

    The agent works in the normalised action space ``[-1, 1]^|A|``: :meth:`predict` returns
    such actions and :meth:`observe` expects them (use :meth:`to_env_action` to map to the
    environment's bounds; :func:`klsac_core.training.train` does it).

    Args:
        observation_space: 1-D Box; its bounds normalise states (infinite bounds are fitted
            from warm-up data).
        action_space: 1-D Box with finite bounds.
        config: hyper-parameters (default: :class:`KLSACConfig`).
        seed: seeds every generator of the agent (numpy for sampling, torch for the actor).
    """

    def __init__(self, observation_space: Any, action_space: Any,
                 config: KLSACConfig | None = None, seed: int = 0) -> None:
        self.observation_space = _box(observation_space, "observation_space")
        self.action_space = _box(action_space, "action_space")
        if not (np.all(np.isfinite(self.action_space.low)) and np.all(np.isfinite(self.action_space.high))):
            raise ValueError("action_space: bounds must be finite")
        self.config = config if config is not None else KLSACConfig()
        if not isinstance(self.config, KLSACConfig):
            raise ValueError(f"config: must be a KLSACConfig, got {type(config).__name__}")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        self.obs_dim = int(self.observation_space.shape[0])
        self.act_dim = int(self.action_space.shape[0])
        cfg = self.config

        seeds = np.random.SeedSequence(self.seed).generate_state(3, dtype=np.uint64)
        self.rng = np.random.default_rng(int(seeds[0]))
        self.torch_generator = torch.Generator().manual_seed(int(seeds[1]))
        init_gen = torch.Generator().manual_seed(int(seeds[2]))

        self.obs_normalizer = BoxNormalizer(self.observation_space.low, self.observation_space.high, "obs")
        self.act_normalizer = BoxNormalizer(self.action_space.low, self.action_space.high, "action")
        self.actor = SquashedGaussianActor(self.obs_dim, self.act_dim, cfg.actor.hidden_sizes,
                                           cfg.actor.log_std_min, cfg.actor.log_std_max, init_gen)
        if cfg.actor.init_std is not None:
            self.actor.set_initial_std(cfg.actor.init_std)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor.lr)
        self.log_alpha = torch.tensor(float(np.log(cfg.actor.alpha)), requires_grad=cfg.actor.auto_alpha)
        self.alpha_optimizer = (
            torch.optim.Adam([self.log_alpha], lr=cfg.actor.alpha_lr) if cfg.actor.auto_alpha else None
        )
        self.target_entropy = (
            float(cfg.actor.target_entropy) if cfg.actor.target_entropy is not None else -float(self.act_dim)
        )
        self._input_map = _resolve_callable(cfg.kernel.input_map)
        self._lookahead = _resolve_callable(cfg.actor.lookahead, "actor.lookahead")
        self.dictionary = ALDDictionary(self.obs_dim + self.act_dim + self._map_dim(), cfg.kernel.sigma, cfg.kernel.mu,
                                        cfg.kernel.max_size, cfg.kernel.jitter)
        self.buffer = ReplayBuffer(self.obs_dim, self.act_dim, cfg.buffer.capacity)
        # Demonstration store for the behaviour-cloning term: states and the demonstrator's
        # own (clean) actions; the executed transitions also go into ``buffer``.
        self._demo_obs: list[np.ndarray] = []
        self._demo_action: list[np.ndarray] = []
        self._demo_arrays: tuple[np.ndarray, np.ndarray] | None = None
        # Successful training episodes (agent.self_imitation): more labels for the same term
        self._sil_obs: list[np.ndarray] = []
        self._sil_action: list[np.ndarray] = []
        self.demo_episodes = 0
        self.w = [np.zeros(0), np.zeros(0)]
        self.w_bar = [np.zeros(0), np.zeros(0)]
        self.env_steps = 0
        self.episodes = 0
        self.critic_updates = 0
        self.actor_updates = 0
        self._ald_mark = 0  # buffer.total_added at the last ALD pass
        self._last_grow_step = 0
        self._force_solve = False
        self._pool: ThreadPoolExecutor | None = None  # critic.workers > 1: the twin solves
        self._last_solve: tuple[float, str, float] = (float("nan"), "none", float("nan"))
        self._torch_w: dict[str, torch.Tensor] = {}
        self._sync_predict_cache()

    # ------------------------------------------------------------------ helpers
    @property
    def alpha(self) -> float:
        return float(torch.exp(self.log_alpha.detach()))

    @property
    def warmed_up(self) -> bool:
        return len(self.dictionary) > 0

    def _sync_predict_cache(self) -> None:
        if self.obs_normalizer.is_fitted:
            self._obs_center = self.obs_normalizer.center.astype(np.float32)
            self._obs_inv_half = (1.0 / self.obs_normalizer.half_range).astype(np.float32)

    def to_env_action(self, action: np.ndarray) -> np.ndarray:
        """Map an action in ``[-1, 1]`` to the action space bounds (float, clipped)."""
        return self.act_normalizer.denormalize(np.clip(action, -1.0, 1.0))

    def from_env_action(self, action: np.ndarray) -> np.ndarray:
        """Map an action in the action space bounds to ``[-1, 1]``."""
        return self.act_normalizer.normalize(action)

    def _check_obs(self, obs: Any, name: str = "obs") -> np.ndarray:
        return as_float_array(obs, name, trailing=(self.obs_dim,), ndim=(1, 2))

    def _norm_obs(self, obs: np.ndarray) -> np.ndarray:
        return self.obs_normalizer.normalize(obs)

    def _sa(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """``c = concat(normalised s, kappa a)`` (Section 3.1, ``kappa = kernel.action_scale``,
        1 in the paper); actions are already in [-1, 1]."""
        return self._c(self._norm_obs(obs), np.clip(action, -1.0, 1.0))

    def _c(self, obs_norm: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Kernel input from a normalised state and an action in [-1, 1] (plus, with
        ``kernel.input_map``, ``map_scale * f(s, a)`` on the de-normalised state)."""
        kappa = self.config.kernel.action_scale
        parts = [obs_norm, action if kappa == 1.0 else kappa * action]
        if self._input_map is not None:
            with torch.no_grad():
                extra = self._mapped(torch.as_tensor(self.obs_normalizer.denormalize(obs_norm)),
                                     torch.as_tensor(np.asarray(action, dtype=np.float64)))
            parts.append(extra.numpy().astype(np.float64))
        return np.concatenate(parts, axis=-1)

    def _map_dim(self) -> int:
        """Width ``k`` of the ``kernel.input_map`` output (0 without one), from one probe
        call at the centre of the observation space (0 where a bound is infinite)."""
        if self._input_map is None:
            return 0
        low, high = self.observation_space.low, self.observation_space.high
        mid = np.where(np.isfinite(low) & np.isfinite(high), 0.5 * (low.astype(np.float64) + high), 0.0)
        out = self._mapped(torch.as_tensor(mid[None, :]), torch.zeros((1, self.act_dim), dtype=torch.float64))
        return int(out.shape[1])

    def _mapped(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``map_scale * input_map(obs, action)``, checked for shape."""
        assert self._input_map is not None
        out = self._input_map(obs, action)
        if not isinstance(out, torch.Tensor) or out.ndim != 2 or out.shape[0] != obs.shape[0]:
            raise ValueError(f"kernel.input_map: must return a (batch, k) tensor, got "
                             f"{getattr(out, 'shape', type(out).__name__)} for batch {obs.shape[0]}")
        return self.config.kernel.map_scale * out

    def kernel_input_torch(self, obs_norm: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """:meth:`_sa` in torch (differentiable in ``action``)."""
        kappa = self.config.kernel.action_scale
        parts = [obs_norm, action if kappa == 1.0 else kappa * action]
        if self._input_map is not None:
            half = torch.as_tensor(self.obs_normalizer.half_range, dtype=obs_norm.dtype)
            center = torch.as_tensor(self.obs_normalizer.center, dtype=obs_norm.dtype)
            parts.append(self._mapped(obs_norm.detach() * half + center, action))
        return torch.cat(parts, dim=-1)

    # ------------------------------------------------------------------ acting
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action(s) in ``[-1, 1]`` for ``obs`` of shape ``(obs_dim,)`` or ``(B, obs_dim)``.

        During warm-up with ``agent.warmup_policy: uniform`` stochastic calls return uniform
        random actions. Stochastic samples draw from the agent's torch generator.

        Raises:
            ValueError: wrong shape or NaN/inf in ``obs``.
        """
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise ValueError(f"obs: expected shape ({self.obs_dim},) or (B, {self.obs_dim}), got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError("obs: contains NaN or inf")
        if not deterministic and not self.warmed_up and self.config.agent.warmup_policy == "uniform":
            shape = (self.act_dim,) if x.ndim == 1 else (x.shape[0], self.act_dim)
            return self.rng.uniform(-1.0, 1.0, size=shape)
        if not self.obs_normalizer.is_fitted:
            # infinite declared bounds before the warm-up fit: centre 0, unit scale
            xn = np.clip(x, -1.0, 1.0).astype(np.float32)
        else:
            xn = np.clip((x.astype(np.float32) - self._obs_center) * self._obs_inv_half, -1.0, 1.0)
        with torch.inference_mode():
            t = torch.from_numpy(np.ascontiguousarray(xn))
            if x.ndim == 1:
                t = t.unsqueeze(0)
            a, _ = self.actor.sample(t, self.torch_generator, deterministic=deterministic)
        out = a.numpy().astype(np.float64)
        return out[0] if x.ndim == 1 else out

    def policy(self) -> ActorPolicy:
        """Inference-only snapshot of the current actor (independent copy)."""
        if not self.obs_normalizer.is_fitted:
            raise ValueError("obs: observation bounds are not fitted yet (warm-up not finished)")
        return ActorPolicy.from_state_bytes(self._policy_bytes())

    def _policy_bytes(self) -> bytes:
        low = self.obs_normalizer.low if self.obs_normalizer.is_fitted else np.full(self.obs_dim, -1.0)
        high = self.obs_normalizer.high if self.obs_normalizer.is_fitted else np.full(self.obs_dim, 1.0)
        return policy_state_bytes(self.actor, low, high, self.actor_updates)

    # ------------------------------------------------------------------ learning
    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool, truncated: bool) -> UpdateStats | None:
        """Store a transition and run whatever Algorithm 2 schedules at this step.

        Args:
            obs, next_obs: ``(obs_dim,)`` observations.
            action: ``(act_dim,)`` action in ``[-1, 1]`` (as returned by :meth:`predict`).
            reward: raw environment reward (``critic.reward_scale`` is applied internally).
            terminated: true terminal state (no bootstrap).
            truncated: time-limit cut (bootstraps; not a termination).

        Returns:
            :class:`UpdateStats` when an update ran, else ``None``.

        Raises:
            ValueError: wrong shapes, NaN/inf, or an action outside ``[-1, 1]``.
        """
        a = as_float_array(action, "action", trailing=(self.act_dim,), ndim=(1,))
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError("action: must lie in [-1, 1] (the agent's normalised action space)")
        self.buffer.add(obs, a, reward, next_obs, terminated, truncated)
        self.env_steps += 1
        if terminated or truncated:
            self.episodes += 1
        if self.env_steps < self.config.agent.warmup_steps:
            return None
        t0 = time.perf_counter()
        added = 0
        if not self.warmed_up:
            added = self.build_dictionary()
        elif (self.config.kernel.dictionary == "grow"
              and self.env_steps - self._last_grow_step >= self.config.kernel.grow_interval):
            added = self.grow_dictionary()
        if (self.env_steps - self.config.agent.warmup_steps) % self.config.agent.update_every != 0:
            return None
        return self.update(atoms_added=added, t0=t0)

    # ------------------------------------------------------------------ demonstrations
    @property
    def demo_size(self) -> int:
        """Number of stored demonstration states (labels for the behaviour-cloning term)."""
        return len(self._demo_obs)

    def add_demonstration(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                          terminated: bool, truncated: bool, expert_action: np.ndarray | None = None) -> None:
        """Store one demonstration transition; no update runs.

        The executed transition ``(obs, action, reward, next_obs)`` goes into the replay
        buffer (the LS²BR data of Eqs. (17)-(18)); ``(obs, expert_action)`` goes into the
        demonstration store that the behaviour-cloning term (``actor.bc_weight``) reads.
        ``expert_action`` defaults to ``action`` (a demonstration executed without noise).
        The step counts as an environment step (and episode, when it ends one).

        Raises:
            ValueError: wrong shapes, NaN/inf, or an action outside ``[-1, 1]``.
        """
        a = as_float_array(action, "action", trailing=(self.act_dim,), ndim=(1,))
        label = a if expert_action is None else as_float_array(
            expert_action, "expert_action", trailing=(self.act_dim,), ndim=(1,))
        for name, arr in (("action", a), ("expert_action", label)):
            if np.any(np.abs(arr) > 1.0 + 1e-6):
                raise ValueError(f"{name}: must lie in [-1, 1] (the agent's normalised action space)")
        o = self._check_obs(obs)
        if o.ndim != 1:
            raise ValueError(f"obs: expected shape ({self.obs_dim},), got {o.shape}")
        self.buffer.add(o, a, reward, next_obs, terminated, truncated)
        self._demo_obs.append(o.copy())
        self._demo_action.append(np.clip(label, -1.0, 1.0))
        self._demo_arrays = None
        self.env_steps += 1
        if terminated or truncated:
            self.episodes += 1
            self.demo_episodes += 1

    @property
    def imitation_size(self) -> int:
        """Number of stored self-imitation states (``agent.self_imitation``)."""
        return len(self._sil_obs)

    def add_imitation(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """Add the states and executed actions of a successful training episode to the
        behaviour-cloning store (``agent.self_imitation``). The transitions themselves are
        already in the replay buffer (:meth:`observe`); nothing else changes.

        Raises:
            ValueError: wrong shapes, NaN/inf, or an action outside ``[-1, 1]``.
        """
        o = self._check_obs(obs)
        a = as_float_array(actions, "actions", trailing=(self.act_dim,), ndim=(2,))
        if o.ndim != 2 or o.shape[0] != a.shape[0]:
            raise ValueError(f"obs: expected shape ({a.shape[0]}, {self.obs_dim}), got {o.shape}")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError("actions: must lie in [-1, 1] (the agent's normalised action space)")
        self._sil_obs.extend(np.array(x, dtype=np.float64) for x in o)
        self._sil_action.extend(np.clip(x, -1.0, 1.0) for x in a)
        self._demo_arrays = None

    def _stack(self, obs: list[np.ndarray], action: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        if obs:
            return np.stack(obs), np.stack(action)
        return np.zeros((0, self.obs_dim)), np.zeros((0, self.act_dim))

    def _demos(self) -> tuple[np.ndarray, np.ndarray]:
        """The behaviour-cloning store: demonstrations, then self-imitation states."""
        if self._demo_arrays is None:
            self._demo_arrays = self._stack(self._demo_obs + self._sil_obs, self._demo_action + self._sil_action)
        return self._demo_arrays

    def pretrain(self) -> dict[str, float]:
        """End of the demonstration phase: build the dictionary (Algorithm 2 lines 1-2, on
        the demonstrations) once ``agent.warmup_steps`` transitions are stored, then run
        ``actor.bc_pretrain_steps`` behaviour-cloning steps on the demonstration store.

        Returns:
            ``{"atoms_added", "bc_steps", "bc_loss"}`` (``bc_loss`` of the last step, NaN
            if none ran).
        """
        added = 0
        if not self.warmed_up and len(self.buffer) >= self.config.agent.warmup_steps:
            added = self.build_dictionary()
        cfg = self.config.actor
        steps = cfg.bc_pretrain_steps if self.demo_size else 0
        loss = float("nan")
        if steps:
            if not self.obs_normalizer.is_fitted:
                raise ValueError("agent.warmup_steps: behaviour-cloning pre-training needs fitted observation "
                                 "bounds; make warmup_steps <= the demonstration steps")
            opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.bc_pretrain_lr)
            for _ in range(steps):
                bc = self._bc_loss()
                opt.zero_grad(set_to_none=True)
                bc.backward()
                opt.step()
                loss = float(bc.detach())
        return {"atoms_added": float(added), "bc_steps": float(steps), "bc_loss": loss}

    def _bc_loss(self) -> torch.Tensor:
        """Behaviour cloning ``mean ||tanh(mean(s)) - a_E||^2`` on a batch of demonstration
        states (the deterministic action, the one a deployed policy takes)."""
        obs, label = self._demos()
        idx = self.rng.integers(0, obs.shape[0], size=self.config.actor.batch_size)
        s = torch.as_tensor(self._norm_obs(obs[idx]), dtype=torch.float32)
        mean, _ = self.actor(s)
        return ((torch.tanh(mean) - torch.as_tensor(label[idx], dtype=torch.float32)) ** 2).mean()

    def build_dictionary(self) -> int:
        """Algorithm 2 lines 1-2: fit infinite observation bounds (every bound with
        ``agent.obs_bounds: data``) on the warm-up data, then
        build the dictionary with Algorithm 1 over every stored ``(s, a)``.

        Returns:
            Number of atoms added.
        """
        if len(self.buffer) == 0:
            raise ValueError("buffer: is empty; collect warm-up transitions before building the dictionary")
        idx = self.buffer.ordered_indices()
        from_data = self.config.agent.obs_bounds == "data" and len(self.dictionary) == 0
        if from_data or not self.obs_normalizer.is_fitted:
            self.obs_normalizer.fit(np.concatenate([self.buffer.obs[idx], self.buffer.next_obs[idx]]),
                                    self.config.agent.obs_bound_margin, replace_finite=from_data,
                                    min_span=self.config.agent.obs_min_span)
            self._sync_predict_cache()
        stats = self.dictionary.update(self._sa(self.buffer.obs[idx], self.buffer.action[idx]))
        self._ald_mark = self.buffer.total_added
        self._last_grow_step = self.env_steps
        self._resize_weights()
        return stats.added

    def grow_dictionary(self) -> int:
        """Run Algorithm 1 on transitions stored since the last pass (``kernel.dictionary:
        grow``); critic weights of new atoms are padded with zeros and re-solved at the
        next critic update.

        Returns:
            Number of atoms added.
        """
        if not self.warmed_up:
            raise ValueError("dictionary: is empty; build it before growing it")
        idx = self.buffer.indices_since(self._ald_mark)
        added = 0
        if idx.size:
            added = self.dictionary.update(self._sa(self.buffer.obs[idx], self.buffer.action[idx])).added
        self._ald_mark = self.buffer.total_added
        self._last_grow_step = self.env_steps
        if added:
            self._resize_weights()
            self._force_solve = True
        return added

    def _resize_weights(self) -> None:
        d = len(self.dictionary)
        for lst in (self.w, self.w_bar):
            for i in range(2):
                old = lst[i]
                if old.shape[0] != d:
                    new = np.zeros(d)
                    new[: old.shape[0]] = old
                    lst[i] = new
        self._torch_w.clear()

    def _next_action_samples(self, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K samples ``a' ~ pi(.|s')`` (the torch generator): kernel inputs ``c'`` of the
        ``n K`` pairs and ``log pi(a'|s')`` averaged over the K samples (the entropy the
        actor uses, ``actor.entropy``, so Eq. (14)'s soft value and Eq. (20) agree)."""
        k = self.config.critic.n_action_samples
        n = next_obs.shape[0]
        s_norm = self._norm_obs(next_obs)
        with torch.no_grad():
            t = torch.as_tensor(np.repeat(s_norm, k, axis=0), dtype=torch.float32)
            u, mean, log_std = self.actor.sample_pre_tanh(t, self.torch_generator)
            a = torch.tanh(u)
            logp = entropy_log_prob(u, mean, log_std, self.config.actor.entropy)
        a_np = a.numpy().astype(np.float64)
        c_next = self._c(np.repeat(s_norm, k, axis=0), a_np)
        return c_next, logp.numpy().astype(np.float64).reshape(n, k).mean(axis=1)

    def _next_features(self, c_next: np.ndarray, n: int) -> np.ndarray:
        """``phi(c')`` averaged over the K samples of each next state."""
        return self.dictionary.features(c_next).reshape(n, self.config.critic.n_action_samples, -1).mean(axis=1)

    def _next_action_terms(self, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K samples ``a' ~ pi(.|s')``: averaged ``phi(c')`` and ``log pi(a'|s')``."""
        c_next, logp_mean = self._next_action_samples(next_obs)
        return self._next_features(c_next, next_obs.shape[0]), logp_mean

    def _row_terms(self, b: Any, phi: np.ndarray, phi_next: np.ndarray, logp: np.ndarray,
                   i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(M, y)`` of Eqs. (17)-(18) for twin ``i`` on the transitions ``b``."""
        cfg = self.config.critic
        gamma = cfg.gamma if b.steps is None else cfg.gamma ** b.steps.astype(np.float64)
        discount = gamma * (1.0 - b.terminated.astype(np.float64))  # truncation bootstraps
        reward = cfg.reward_scale * b.reward
        if cfg.form == "fixed_point":
            m, y = fixed_point_terms(phi, phi_next, reward, discount, logp, self.alpha)
        else:
            m, y = target_terms(phi, phi_next, reward, discount, logp, self.alpha, self.w_bar[i])
        if cfg.terminal_weight != 1.0:  # weighted Eqs. (17)-(18): A = Phi^T W M, b = Phi^T W y
            weight = np.where(b.terminated, cfg.terminal_weight, 1.0)
            m, y = m * weight[:, None], y * weight
        return m, y

    def _solve_twins_parallel(self, pool: ThreadPoolExecutor) -> list[tuple[np.ndarray, SolveInfo, float, float]]:
        """Both twins' buffer-mode Eq. (19) solves on ``pool``'s threads, equal to the
        sequential :meth:`_solve_critic` calls: the next-action samples are drawn first in
        the same order (twin 0's chunks, then twin 1's), the numpy work (kernels and the
        ``Phi^T M`` accumulation, which release the GIL) then runs side by side."""
        cfg = self.config.critic
        all_idx = self.critic_rows()
        batches = [self._transitions(all_idx[s : s + cfg.chunk_size]) for s in range(0, all_idx.size, cfg.chunk_size)]
        samples = [[self._next_action_samples(b.next_obs) for b in batches] for _ in range(2)]
        phis = list(pool.map(lambda b: self.dictionary.features(self._sa(b.obs, b.action)), batches))

        def twin(i: int) -> tuple[np.ndarray, SolveInfo, float, float]:
            acc = LS2BRAccumulator(len(self.dictionary))
            first: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
            for b, phi, (c_next, logp) in zip(batches, phis, samples[i]):
                m, y = self._row_terms(b, phi, self._next_features(c_next, phi.shape[0]), logp, i)
                acc.add(phi, m, y)
                if first is None:
                    first = (phi[:256], m[:256], y[:256])
            w, info = acc.solve(cfg.ridge)
            assert first is not None
            phi0, m0, y0 = first
            return w, info, soft_bellman_residual(m0, y0, w), float(np.mean(phi0 @ w))

        return list(pool.map(twin, range(2)))

    def _transitions(self, idx: np.ndarray) -> Any:
        """The critic's rows at storage indices ``idx``: one-step transitions, or with
        ``critic.n_step > 1`` the n-step rows of :meth:`ReplayBuffer.n_step`."""
        cfg = self.config.critic
        return self.buffer.get(idx) if cfg.n_step == 1 else self.buffer.n_step(idx, cfg.n_step, cfg.gamma)

    def _critic_terms(self, idx: np.ndarray, i: int,
                      phi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        b = self._transitions(idx)
        if phi is None:
            phi = self.dictionary.features(self._sa(b.obs, b.action))
        phi_next, logp = self._next_action_terms(b.next_obs)
        m, y = self._row_terms(b, phi, phi_next, logp, i)
        return phi, m, y

    def _solve_critic(self, i: int, phi_cache: list[np.ndarray] | None = None,
                      ) -> tuple[np.ndarray, SolveInfo, float, float]:
        """Eq. (19) for twin ``i``: batch mode on an independent batch, buffer mode over
        every stored transition (chunked accumulation of Eqs. (17)-(18)).

        In buffer mode both twins use the same rows, so ``phi(c)`` of each chunk is the
        same for both: twin 0 fills ``phi_cache`` (a list, when given) and twin 1 reads it
        back instead of recomputing the kernel (only the next-action samples differ)."""
        cfg = self.config.critic
        if cfg.data == "batch":
            idx = self.rng.integers(0, len(self.buffer), size=cfg.batch_size)
            phi, m, y = self._critic_terms(idx, i)
            w, info = solve_ridge_system(phi, m, y, cfg.ridge)
            return w, info, soft_bellman_residual(m, y, w), float(np.mean(phi @ w))
        acc = LS2BRAccumulator(len(self.dictionary))
        chunks = []
        all_idx = self.critic_rows()
        reuse = phi_cache is not None and len(phi_cache) > 0
        for k, start in enumerate(range(0, all_idx.size, cfg.chunk_size)):
            cached = phi_cache[k] if reuse and phi_cache is not None else None
            phi, m, y = self._critic_terms(all_idx[start : start + cfg.chunk_size], i, cached)
            if phi_cache is not None and not reuse:
                phi_cache.append(phi)
            acc.add(phi, m, y)
            chunks.append((phi[:256], m[:256], y[:256]))
        w, info = acc.solve(cfg.ridge)
        phi, m, y = chunks[0]
        return w, info, soft_bellman_residual(m, y, w), float(np.mean(phi @ w))

    def critic_rows(self) -> np.ndarray:
        """Buffer indices of the whole-buffer solve, oldest first: every stored transition,
        or with ``critic.window`` the demonstrations still stored plus the newest
        ``window`` others."""
        idx = self.buffer.ordered_indices()
        window = self.config.critic.window
        if window is None or idx.size <= window:
            return idx
        overwritten = max(0, self.buffer.total_added - self.buffer.capacity)
        n_demo = max(0, min(self.demo_size - overwritten, idx.size))  # demonstrations come first
        rest = idx[n_demo:]
        return np.concatenate([idx[:n_demo], rest[-window:]]) if rest.size > window else idx

    def update(self, atoms_added: int = 0, t0: float | None = None) -> UpdateStats:
        """One scheduled update: twin critic solves (Eq. 19) with EMA targets, then the
        delayed actor / temperature update (Eqs. 20-22).

        Raises:
            ValueError: no dictionary yet (warm-up not finished).
        """
        if not self.warmed_up:
            raise ValueError("dictionary: is empty; cannot solve the critic before the dictionary is built")
        t0 = time.perf_counter() if t0 is None else t0
        cfg = self.config
        solve = cfg.critic.data == "batch" or self._force_solve or (
            self.critic_updates % cfg.critic.buffer_solve_interval == 0)
        if solve:
            residuals, methods, q_mean = [], [], float("nan")
            # phi(c) of the solve's rows, shared by the twins while it fits in memory
            rows = 0 if cfg.critic.data == "batch" else len(self.critic_rows())
            fits = rows * len(self.dictionary) * 8 <= _PHI_CACHE_BYTES
            if cfg.critic.data == "buffer" and fits and cfg.critic.workers > 1:
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(cfg.critic.workers, thread_name_prefix="klsac-solve")
                solved = self._solve_twins_parallel(self._pool)
            else:
                phi_cache: list[np.ndarray] | None = [] if fits else None
                solved = [self._solve_critic(i, phi_cache) for i in range(2)]
            for i, (w, info, res, qm) in enumerate(solved):
                first = not np.any(self.w_bar[i])
                self.w[i] = w
                if cfg.critic.form == "fixed_point" and first:
                    self.w_bar[i] = w.copy()
                else:
                    self.w_bar[i] = ema_update(self.w_bar[i], w, cfg.critic.tau)
                residuals.append(res)
                methods.append(info.method)
                if i == 0:
                    q_mean = qm
            self._torch_w.clear()
            self._force_solve = False
            method = methods[0] if methods[0] == methods[1] else "+".join(methods)
            self._last_solve = (float(np.mean(residuals)), method, q_mean)
        self.critic_updates += 1

        actor_updated, (actor_loss, alpha_loss, entropy, bc_loss, ratio) = self._actor_phase()
        residual, method, q_mean = self._last_solve
        return UpdateStats(
            env_steps=self.env_steps, critic_updates=self.critic_updates, critic_solved=solve,
            critic_residual=residual, critic_method=method, q_mean=q_mean,
            dictionary_size=len(self.dictionary), atoms_added=atoms_added,
            actor_updated=actor_updated, actor_loss=actor_loss, alpha_loss=alpha_loss,
            alpha=self.alpha, entropy=entropy, seconds=time.perf_counter() - t0,
            bc_loss=bc_loss, q_entropy_ratio=ratio,
        )

    def _actor_phase(self) -> tuple[bool, tuple[float, float, float, float, float]]:
        """The delayed actor update of Algorithm 2 (Table 2: every ``actor.update_delay``
        updates or episodes, ``actor.gradient_steps`` steps of :meth:`_actor_step`).

        Returns:
            ``(ran, last step's (loss, alpha_loss, entropy, bc_loss, q_entropy_ratio))``,
            NaNs when it did not run.
        """
        cfg = self.config.actor
        count = self.critic_updates if cfg.delay_unit == "updates" else self.episodes
        nan = float("nan")
        last = (nan, nan, nan, nan, nan)
        if count % cfg.update_delay != 0:
            return False, last
        for _ in range(cfg.gradient_steps):
            last = self._actor_step()
        return True, last

    def _critic_weights_torch(self, which: str) -> list[torch.Tensor]:
        cached = self._torch_w.get(which)
        if cached is None:
            src = self.w if which == "online" else self.w_bar
            cached = torch.as_tensor(np.stack(src), dtype=torch.float32)
            self._torch_w[which] = cached
        return [cached[0], cached[1]]

    def q_values_torch(self, obs_norm: torch.Tensor, action: torch.Tensor,
                       which: str = "online") -> tuple[torch.Tensor, torch.Tensor]:
        """Twin ``Q_i(s, a) = w_i^T phi(c)`` (Eq. (11)) in torch, differentiable in ``action``."""
        return self._q_of_features(self.dictionary.features_torch(self.kernel_input_torch(obs_norm, action)), which)

    def _q_of_features(self, phi: torch.Tensor, which: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Twin ``Q_i = w_i^T phi`` (Eq. (11)) of given features."""
        w1, w2 = self._critic_weights_torch(which)
        return phi @ w1, phi @ w2

    def _actor_q(self, obs_norm: torch.Tensor, action: torch.Tensor,
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The twin ``Q_i(s, a)`` the actor step ascends (Eq. (20); ``critic.actor_weights``)
        and the kernel features ``phi(c)`` they were computed from (the novelty term's)."""
        if self._lookahead is not None:
            return self._lookahead_q(obs_norm, action)
        phi = self.dictionary.features_torch(self.kernel_input_torch(obs_norm, action))
        q1, q2 = self._q_of_features(phi, self.config.critic.actor_weights)
        return q1, q2, phi

    def _lookahead_q(self, obs_norm: torch.Tensor, action: torch.Tensor,
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``actor.lookahead``: the actor's ``Q_i(s, a)`` as a one-step model lookahead,
        ``reward_scale r^(s, a) + gamma Q_i(s^', tanh(mean(s^')))``, where
        ``(s^', r^) = lookahead(s, a)`` is a known differentiable model (e.g. the arm's
        kinematics and the task's reward, ``ur5_sim_bridge.envs.task:lookahead_model``) and
        the critic values the predicted state under the current deterministic policy
        (SVG(1)-style value expansion, Heess et al. 2015; Feinberg et al. 2018): the action's
        immediate effect comes from the model, what follows from the critic. A model that
        returns a third tensor, the probability ``c`` that the episode goes on after the step
        (e.g. ``lookahead_model_contact``: a table contact ends it), discounts the critic's
        part by it: ``reward_scale r^ + gamma c min Q(...)``. With
        ``actor.lookahead_next: fixed`` the next action is held fixed in the gradient (the
        critic acts as a state value, differentiated through ``s^'`` only); with ``policy``
        the gradient also flows through ``tanh(mean(s^'))``, i.e. the critic's own action
        gradient at ``s^'``. Returns the twins and the predicted next state's features."""
        assert self._lookahead is not None
        half = torch.as_tensor(self.obs_normalizer.half_range, dtype=obs_norm.dtype)
        center = torch.as_tensor(self.obs_normalizer.center, dtype=obs_norm.dtype)
        out = self._lookahead(obs_norm * half + center, action)
        nxt, r = out[0], out[1]
        cont = out[2] if len(out) == 3 else None
        if not (isinstance(nxt, torch.Tensor) and isinstance(r, torch.Tensor)) or nxt.shape != obs_norm.shape \
                or r.shape != obs_norm.shape[:1] or len(out) not in (2, 3) \
                or (cont is not None and (not isinstance(cont, torch.Tensor) or cont.shape != r.shape)):
            raise ValueError(f"actor.lookahead: must return ((B, {self.obs_dim}), (B,)[, (B,)]) tensors, got "
                             f"{[getattr(x, 'shape', type(x).__name__) for x in out]}")
        nxt_norm = torch.clamp((nxt.to(obs_norm.dtype) - center) / half, -1.0, 1.0)
        mean, _ = self.actor(nxt_norm)
        a_next = torch.tanh(mean)
        if self.config.actor.lookahead_next == "fixed":
            a_next = a_next.detach()  # the critic as a state value: no action gradient of Q at s'
        phi = self.dictionary.features_torch(self.kernel_input_torch(nxt_norm, a_next))
        q1, q2 = self._q_of_features(phi, self.config.critic.actor_weights)
        cfg = self.config.critic
        r_scaled = cfg.reward_scale * r.to(q1.dtype)
        disc = cfg.gamma if cont is None else cfg.gamma * cont.to(q1.dtype)
        return r_scaled + disc * q1, r_scaled + disc * q2, phi

    def _actor_step(self) -> tuple[float, float, float, float, float]:
        """Reparameterised actor step on ``J_pi`` (Eq. 20; gradient Eq. 21; Adam in place of
        the plain SGD of Eq. 22) against ``min(Q1, Q2)``, plus the temperature step.

        ``actor.q_weight`` scales the Eq. (20) term (divided by ``mean |min Q|`` with
        ``actor.q_normalize``); with ``actor.q_action: mean`` its ``Q`` is taken at the
        deterministic ``tanh(mean(s))`` (TD3+BC) and ``alpha log pi`` at the sample (the
        squashed density, or the pre-tanh Gaussian's with ``actor.entropy: gaussian``); with
        demonstrations stored, ``actor.bc_weight`` adds the behaviour-cloning term of
        :meth:`_bc_loss`.

        Returns:
            ``(loss, alpha_loss, entropy, bc_loss, q_entropy_ratio)``.
        """
        cfg = self.config.actor
        idx = self.rng.integers(0, len(self.buffer), size=cfg.batch_size)
        obs = torch.as_tensor(self._norm_obs(self.buffer.obs[idx]), dtype=torch.float32)
        u, mean_u, log_std = self.actor.sample_pre_tanh(obs, self.torch_generator)
        action = torch.tanh(u)
        logp = entropy_log_prob(u, mean_u, log_std, cfg.entropy)
        if cfg.q_action == "mean":
            mean, _ = self.actor(obs)
            q1, q2, phi = self._actor_q(obs, torch.tanh(mean))
        else:
            q1, q2, phi = self._actor_q(obs, action)
        alpha = self.log_alpha.detach().exp()
        q = torch.minimum(q1, q2)
        q_abs = float(q.detach().abs().mean())
        ratio = q_abs / max(float((alpha * logp.detach()).abs().mean()), 1e-12)
        scale = 1.0 / max(q_abs, 1e-6) if cfg.q_normalize else 1.0
        loss = cfg.q_weight * scale * (alpha * logp - q).mean()
        if cfg.novelty_weight > 0:
            loss = loss + cfg.novelty_weight * novelty_residual(phi).mean()
        bc_value = float("nan")
        if cfg.bc_weight > 0 and (self.demo_size or self.imitation_size):
            bc = self._bc_loss()
            loss = loss + cfg.bc_weight * bc
            bc_value = float(bc.detach())
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip)
        self.actor_optimizer.step()
        self.actor_updates += 1
        alpha_loss = float("nan")
        if self.alpha_optimizer is not None:
            a_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_optimizer.zero_grad(set_to_none=True)
            a_loss.backward()
            self.alpha_optimizer.step()
            alpha_loss = float(a_loss.detach())
        return float(loss.detach()), alpha_loss, float(-logp.detach().mean()), bc_value, ratio

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | Path) -> Path:
        """Atomically write a complete, pickle-free checkpoint to ``directory``."""
        arrays: dict[str, np.ndarray] = {
            "atoms": self.dictionary.atoms.copy(),
            "kernel_inverse": self.dictionary.kernel_inverse.copy(),
            "obs_space_low": np.asarray(self.observation_space.low, dtype=np.float64),
            "obs_space_high": np.asarray(self.observation_space.high, dtype=np.float64),
            "act_space_low": np.asarray(self.action_space.low, dtype=np.float64),
            "act_space_high": np.asarray(self.action_space.high, dtype=np.float64),
            "obs_norm_low": self.obs_normalizer.low.copy(),
            "obs_norm_high": self.obs_normalizer.high.copy(),
            "demo_obs": self._stack(self._demo_obs, self._demo_action)[0],
            "demo_action": self._stack(self._demo_obs, self._demo_action)[1],
            "sil_obs": self._stack(self._sil_obs, self._sil_action)[0],
            "sil_action": self._stack(self._sil_obs, self._sil_action)[1],
        }
        for i in range(2):
            arrays[f"w{i}"] = self.w[i].copy()
            arrays[f"w_bar{i}"] = self.w_bar[i].copy()
        state = {
            "klsac_core_version": __version__,
            "config": config_to_dict(self.config),
            "seed": self.seed,
            "obs_dtype": str(self.observation_space.dtype),
            "act_dtype": str(self.action_space.dtype),
            "counters": {
                "env_steps": self.env_steps, "episodes": self.episodes,
                "critic_updates": self.critic_updates, "actor_updates": self.actor_updates,
                "ald_mark": self._ald_mark, "last_grow_step": self._last_grow_step,
                "dictionary_version": self.dictionary.version,
                "demo_episodes": self.demo_episodes,
            },
            "force_solve": self._force_solve,
            "last_solve": list(self._last_solve),
            "numpy_rng": self.rng.bit_generator.state,
        }
        torch_state = {
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "alpha_optimizer": None if self.alpha_optimizer is None else self.alpha_optimizer.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "torch_generator": self.torch_generator.get_state(),
        }
        bio = io.BytesIO()
        torch.save(torch_state, bio)
        files = {
            _STATE_FILE: json.dumps(state, indent=1, allow_nan=True).encode("utf-8"),
            _ARRAYS_FILE: np_save(arrays),
            _BUFFER_FILE: np_save(self.buffer.state_arrays()),
            POLICY_FILE: self._policy_bytes(),
            _TORCH_FILE: bio.getvalue(),
        }
        return write_checkpoint(directory, files)

    @classmethod
    def load(cls, directory: str | Path) -> KLSAC:
        """Restore an agent written by :meth:`save`; it resumes exactly where it stopped.

        Raises:
            CheckpointError: missing, corrupted or inconsistent checkpoint.
        """
        files = read_checkpoint(directory, [_STATE_FILE, _ARRAYS_FILE, _BUFFER_FILE, POLICY_FILE, _TORCH_FILE])
        part = _STATE_FILE
        try:
            state = json.loads(files[_STATE_FILE].decode("utf-8"))
            if not isinstance(state, dict):
                raise TypeError(f"expected a JSON object, got {type(state).__name__}")
            part = _ARRAYS_FILE
            arrays = np_load(files[_ARRAYS_FILE])
            part = _BUFFER_FILE
            buffer_arrays = np_load(files[_BUFFER_FILE])
            part = _TORCH_FILE
            # weights_only: a pickle payload is refused (UnpicklingError), never run
            torch_state = torch.load(io.BytesIO(files[_TORCH_FILE]), weights_only=True)
            part = POLICY_FILE
            policy = ActorPolicy.from_state_bytes(files[POLICY_FILE])
            part = "the checkpoint's content"
            config = config_from_dict(state["config"])
            # the actor the config describes, on the meta device (no memory), must be the
            # stored one: a doctored hidden size is refused before it is allocated
            want = actor_shapes(arrays["obs_space_low"].size, arrays["act_space_low"].size,
                                config.actor.hidden_sizes, config.actor.log_std_min, config.actor.log_std_max)
            have = {k: tuple(v.shape) for k, v in policy.actor.state_dict().items()}
            if want != have:
                raise ValueError(f"actor.hidden_sizes {list(config.actor.hidden_sizes)} does not match the stored "
                                 f"actor {have}")
            obs_space = gym.spaces.Box(arrays["obs_space_low"], arrays["obs_space_high"],
                                       dtype=np.dtype(state["obs_dtype"]))
            act_space = gym.spaces.Box(arrays["act_space_low"], arrays["act_space_high"],
                                       dtype=np.dtype(state["act_dtype"]))
            agent = cls(obs_space, act_space, config, seed=int(state["seed"]))
            agent.obs_normalizer = BoxNormalizer(arrays["obs_norm_low"], arrays["obs_norm_high"], "obs")
            agent._sync_predict_cache()
            agent.dictionary.load_state_arrays(arrays["atoms"], arrays["kernel_inverse"])
            agent.w = [arrays["w0"].copy(), arrays["w1"].copy()]
            agent.w_bar = [arrays["w_bar0"].copy(), arrays["w_bar1"].copy()]
            agent.buffer.load_state_arrays(buffer_arrays)
            agent.actor.load_state_dict(policy.actor.state_dict())
            agent.actor_optimizer.load_state_dict(torch_state["actor_optimizer"])
            if agent.alpha_optimizer is not None:
                agent.alpha_optimizer.load_state_dict(torch_state["alpha_optimizer"])
            with torch.no_grad():
                agent.log_alpha.copy_(torch_state["log_alpha"])
            agent.torch_generator.set_state(torch_state["torch_generator"])
            agent.rng.bit_generator.state = state["numpy_rng"]
            c = state["counters"]
            agent.env_steps, agent.episodes = int(c["env_steps"]), int(c["episodes"])
            agent.critic_updates, agent.actor_updates = int(c["critic_updates"]), int(c["actor_updates"])
            agent._ald_mark, agent._last_grow_step = int(c["ald_mark"]), int(c["last_grow_step"])
            agent.dictionary.version = int(c["dictionary_version"])
            agent.demo_episodes = int(c.get("demo_episodes", 0))
            if "demo_obs" in arrays:  # absent in checkpoints written before demonstrations
                demo_obs, demo_action = arrays["demo_obs"], arrays["demo_action"]
                if demo_obs.shape[1:] != (agent.obs_dim,) or demo_action.shape != (demo_obs.shape[0], agent.act_dim):
                    raise ValueError(f"demo arrays have shapes {demo_obs.shape} and {demo_action.shape}")
                agent._demo_obs = [np.array(o, dtype=np.float64) for o in demo_obs]
                agent._demo_action = [np.array(a, dtype=np.float64) for a in demo_action]
            if "sil_obs" in arrays:  # absent in checkpoints written before self-imitation
                sil_obs, sil_action = arrays["sil_obs"], arrays["sil_action"]
                if sil_obs.shape[1:] != (agent.obs_dim,) or sil_action.shape != (sil_obs.shape[0], agent.act_dim):
                    raise ValueError(f"sil arrays have shapes {sil_obs.shape} and {sil_action.shape}")
                agent._sil_obs = [np.array(o, dtype=np.float64) for o in sil_obs]
                agent._sil_action = [np.array(a, dtype=np.float64) for a in sil_action]
            agent._demo_arrays = None
            agent._force_solve = bool(state["force_solve"])
            r, m, q = state["last_solve"]
            agent._last_solve = (float(r), str(m), float(q))
        except CheckpointError:
            raise
        except MemoryError as err:
            raise CheckpointError(f"checkpoint {directory}: {part}: too large to load") from err
        except Exception as err:  # noqa: BLE001 - KeyError, TypeError, UnpicklingError, ...: all one error kind
            raise CheckpointError(f"checkpoint {directory}: {part}: inconsistent or unreadable ({err!r})") from err
        return agent
