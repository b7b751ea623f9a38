"""Episode loop for any gymnasium environment with a Box action space.

Stats are returned as :class:`EpisodeStats`; nothing here prints (the CLI shows progress).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from .agent import KLSAC, UpdateStats

__all__ = ["Demonstrator", "EpisodeStats", "demonstrate", "episode_scalars", "evaluate", "scale_action", "train",
           "update_scalars"]


class _Predictor(Protocol):
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray: ...


class Demonstrator(Protocol):
    """A policy that shows the task (e.g. ``ur5_sim_bridge.envs.ScriptedExpert``, or a
    teleoperator replayed from a bag): ``reset()`` at every episode start, then
    ``act(obs, info) -> action in [-1, 1]`` with the last step's ``info``."""

    def reset(self) -> None: ...
    def act(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> np.ndarray: ...


@dataclass(frozen=True)
class EpisodeStats:
    """One episode.

    Attributes:
        episode: 0-based index within the call.
        episode_return: undiscounted sum of raw rewards.
        length: steps in the episode.
        terminated / truncated: how it ended.
        success: ``info['success']`` seen true at any step; ``None`` if the env never reports it.
        final_distances: scalar ``info`` entries whose key starts with ``dist`` at the last step.
        env_steps: cumulative environment steps of the agent (or of the evaluation).
        wall_time: seconds spent in the episode.
        updates: agent updates run during the episode.
        critic_residual: mean RMS soft Bellman residual of those updates (NaN if none).
        dictionary_size: kernel atoms at the end (0 for evaluation of a bare policy).
        alpha: entropy temperature at the end (NaN for a bare policy).
    """

    episode: int
    episode_return: float
    length: int
    terminated: bool
    truncated: bool
    success: bool | None
    final_distances: dict[str, float] = field(default_factory=dict)
    env_steps: int = 0
    wall_time: float = 0.0
    updates: int = 0
    critic_residual: float = math.nan
    dictionary_size: int = 0
    alpha: float = math.nan


#: UpdateStats fields logged as TensorBoard scalars (``update/<field>``).
_UPDATE_SCALARS = ("critic_residual", "q_mean", "dictionary_size", "actor_loss", "alpha_loss", "alpha", "entropy",
                   "bc_loss", "q_entropy_ratio", "seconds")


def update_scalars(stats: Any) -> dict[str, float]:
    """The per-update scalars of an :class:`~klsac_core.agent.UpdateStats` as
    ``{"update/<field>": value}`` (NaN for a part that did not run; writers drop those)."""
    return {f"update/{k}": float(getattr(stats, k)) for k in _UPDATE_SCALARS}


def episode_scalars(stats: EpisodeStats) -> dict[str, float]:
    """The scalars of one training episode: return, length, success (if reported) and the
    final ``dist*`` entries, as ``{"episode/<name>": value}``."""
    out = {"episode/return": float(stats.episode_return), "episode/length": float(stats.length)}
    if stats.success is not None:
        out["episode/success"] = float(bool(stats.success))
    out.update({f"episode/{k}": float(v) for k, v in stats.final_distances.items()})
    return out


def scale_action(action: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Map ``action`` in ``[-1, 1]`` linearly onto ``space``'s bounds (clipped), in its dtype."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)


def _distances(info: dict[str, Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in info.items():
        if isinstance(k, str) and k.startswith("dist") and np.ndim(v) == 0:
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                continue
    return out


def _check_env(env: gym.Env) -> gym.spaces.Box:
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"env.action_space: must be a gymnasium Box, got {space!r}")
    return space


def _label_state(teacher: Demonstrator, out: list[tuple[np.ndarray, np.ndarray]], obs: np.ndarray,
                 info: dict[str, Any]) -> None:
    """``agent.expert_relabel``: the teacher's action on a state the learner acts on."""
    out.append((obs, np.clip(np.asarray(teacher.act(obs, info), dtype=np.float64), -1.0, 1.0)))


def _run_episode(
    env: gym.Env, act: Callable[[np.ndarray], np.ndarray], space: gym.spaces.Box,
    reset_seed: int | None, on_step: Callable[[np.ndarray, np.ndarray, float, np.ndarray, bool, bool], Any],
    on_state: Callable[[np.ndarray, dict[str, Any]], Any] | None = None,
) -> tuple[float, int, bool, bool, bool | None, dict[str, Any]]:
    """One episode; ``on_state(obs, info)`` (optional) sees every state acted on with the
    info it came with (the reset's, then each step's)."""
    obs, info = env.reset(seed=reset_seed)
    ret, length, success = 0.0, 0, None
    terminated = truncated = False
    while not (terminated or truncated):
        if on_state is not None:
            on_state(np.asarray(obs), info)
        action = act(np.asarray(obs))
        next_obs, reward, terminated, truncated, info = env.step(scale_action(action, space))
        ret += float(reward)
        length += 1
        if "success" in info:
            success = bool(success) or bool(info["success"])
        on_step(np.asarray(obs), action, float(reward), np.asarray(next_obs), bool(terminated), bool(truncated))
        obs = next_obs
    return ret, length, bool(terminated), bool(truncated), success, info


def demonstrate(env: gym.Env, agent: KLSAC, demonstrator: Demonstrator, episodes: int,
                noise: float, seed: int | None = None) -> list[EpisodeStats]:
    """Collect ``episodes`` demonstration episodes into ``agent`` (``KLSAC.add_demonstration``).

    Each step executes ``clip(a_E + N(0, noise^2), -1, 1)`` and records ``a_E`` as the
    label (DART, Laskey et al. 2017: noise injected while demonstrating, so the data show
    recoveries from the errors a cloned policy makes); ``noise = 0`` executes ``a_E``. The
    noise is drawn from a generator derived from ``agent.seed``.

    Args:
        seed: seed of the first ``env.reset`` (later resets continue the env's RNG);
            ``None`` continues the env's RNG from the start.

    Returns:
        Stats of every demonstration episode (``env_steps`` = the agent's step count).
    """
    if episodes < 0:
        raise ValueError(f"episodes: must be >= 0, got {episodes}")
    if not math.isfinite(noise) or noise < 0:
        raise ValueError(f"noise: must be a finite number >= 0, got {noise!r}")
    space = _check_env(env)
    rng = np.random.default_rng(np.random.SeedSequence([agent.seed, 0xDE70]))
    out: list[EpisodeStats] = []
    for ep in range(episodes):
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed if ep == 0 else None)
        demonstrator.reset()
        ret, length, success = 0.0, 0, None
        terminated = truncated = False
        while not (terminated or truncated):
            label = np.clip(np.asarray(demonstrator.act(np.asarray(obs), info), dtype=np.float64), -1.0, 1.0)
            action = np.clip(label + rng.normal(0.0, noise, size=label.shape), -1.0, 1.0) if noise else label
            next_obs, reward, terminated, truncated, info = env.step(scale_action(action, space))
            agent.add_demonstration(np.asarray(obs), action, float(reward), np.asarray(next_obs),
                                    bool(terminated), bool(truncated), expert_action=label)
            ret += float(reward)
            length += 1
            if "success" in info:
                success = bool(success) or bool(info["success"])
            obs = next_obs
        out.append(EpisodeStats(
            episode=ep, episode_return=ret, length=length, terminated=bool(terminated),
            truncated=bool(truncated), success=success, final_distances=_distances(info),
            env_steps=agent.env_steps, wall_time=time.perf_counter() - t0))
    return out


def train(
    env: gym.Env,
    agent: KLSAC,
    episodes: int,
    callback: Callable[[EpisodeStats], Any] | None = None,
    seed: int | None = None,
    demonstrator: Demonstrator | None = None,
    update_callback: Callable[[UpdateStats], Any] | None = None,
) -> list[EpisodeStats]:
    """Run ``episodes`` training episodes of Algorithm 2.

    With ``agent.demo_episodes > 0`` (config) and no demonstrations stored yet, the
    demonstrations are collected first (:func:`demonstrate`, ``agent.demo_noise``) and
    :meth:`KLSAC.pretrain` runs; they are not among the returned stats or ``episodes``
    (``agent.demo_episodes`` counts them).

    Args:
        env: gymnasium env with a Box action space (actions are scaled from ``[-1, 1]``).
        agent: the learner; ``agent.observe`` is called on every transition.
        episodes: number of episodes.
        callback: called with each :class:`EpisodeStats`; returning ``False`` stops early.
        seed: seed of the first ``env.reset`` (default: ``agent.seed``); later resets
            continue the env's own RNG.
        demonstrator: required when the config asks for demonstrations.
        update_callback: called with every :class:`~klsac_core.agent.UpdateStats` (the
            per-update scalars: losses, Q mean, Q/entropy ratio, BC loss, alpha).

    Returns:
        Stats of every episode run.

    Raises:
        ValueError: ``episodes < 0``, or demonstrations configured without a demonstrator.
    """
    if episodes < 0:
        raise ValueError(f"episodes: must be >= 0, got {episodes}")
    space = _check_env(env)
    stats: list[EpisodeStats] = []
    first_seed: int | None = agent.seed if seed is None else seed
    n_demo = agent.config.agent.demo_episodes
    if n_demo > 0 and agent.demo_episodes == 0:
        if demonstrator is None:
            raise ValueError("agent.demo_episodes: the config asks for demonstrations; pass a demonstrator")
        demonstrate(env, agent, demonstrator, n_demo, agent.config.agent.demo_noise, seed=first_seed)
        agent.pretrain()
        first_seed = None  # continue the env's RNG: no layout is shown twice
    imitate = agent.config.agent.self_imitation
    teacher = demonstrator if agent.config.agent.expert_relabel else None
    if agent.config.agent.expert_relabel and teacher is None:
        raise ValueError("agent.expert_relabel: the teacher labels the visited states; pass a demonstrator")
    for ep in range(episodes):
        t0 = time.perf_counter()
        residuals: list[float] = []
        visited: list[tuple[np.ndarray, np.ndarray]] = []
        labelled: list[tuple[np.ndarray, np.ndarray]] = []

        def on_step(o: np.ndarray, a: np.ndarray, r: float, o2: np.ndarray, te: bool, tr: bool,
                    residuals: list[float] = residuals,
                    visited: list[tuple[np.ndarray, np.ndarray]] = visited) -> None:
            if imitate:
                visited.append((o, np.asarray(a, dtype=np.float64)))
            up: UpdateStats | None = agent.observe(o, a, r, o2, te, tr)
            if up is not None:
                residuals.append(up.critic_residual)
                if update_callback is not None:
                    update_callback(up)

        on_state = None
        if teacher is not None:
            teacher.reset()
            on_state = functools.partial(_label_state, teacher, labelled)
        ret, length, te, tr, success, info = _run_episode(
            env, lambda o: agent.predict(o, deterministic=False), space,
            first_seed if ep == 0 else None, on_step, on_state)
        if imitate and success and visited:
            agent.add_imitation(np.stack([o for o, _ in visited]), np.stack([a for _, a in visited]))
        if labelled:  # DAgger: the teacher's action on every state the learner visited
            agent.add_imitation(np.stack([o for o, _ in labelled]), np.stack([a for _, a in labelled]))
        st = EpisodeStats(
            episode=ep, episode_return=ret, length=length, terminated=te, truncated=tr,
            success=success, final_distances=_distances(info), env_steps=agent.env_steps,
            wall_time=time.perf_counter() - t0, updates=len(residuals),
            critic_residual=float(np.nanmean(residuals)) if residuals and not np.all(np.isnan(residuals)) else math.nan,
            dictionary_size=len(agent.dictionary), alpha=agent.alpha,
        )
        stats.append(st)
        if callback is not None and callback(st) is False:
            break
    return stats


def evaluate(env: gym.Env, policy: _Predictor, episodes: int, seed: int = 0,
             deterministic: bool = True) -> list[EpisodeStats]:
    """Roll out ``policy`` (a :class:`KLSAC` or :class:`~klsac_core.policy.ActorPolicy`)
    without learning; episode ``i`` is reset with ``seed + i``."""
    if episodes < 0:
        raise ValueError(f"episodes: must be >= 0, got {episodes}")
    space = _check_env(env)
    out: list[EpisodeStats] = []
    steps = 0
    for ep in range(episodes):
        t0 = time.perf_counter()
        ret, length, te, tr, success, info = _run_episode(
            env, lambda o: policy.predict(o, deterministic=deterministic), space, seed + ep,
            lambda *args: None)
        steps += length
        out.append(EpisodeStats(
            episode=ep, episode_return=ret, length=length, terminated=te, truncated=tr,
            success=success, final_distances=_distances(info), env_steps=steps,
            wall_time=time.perf_counter() - t0,
            dictionary_size=len(policy.dictionary) if isinstance(policy, KLSAC) else 0,
            alpha=policy.alpha if isinstance(policy, KLSAC) else math.nan,
        ))
    return out
