"""Offline KLSAC: train on a bag's transitions without an environment, then evaluate.

``python -m klsac_ros.bag train --bag BAG [BAG ...] --config config/klsac.yaml --out DIR``:

1. build the dataset (:func:`~klsac_ros.bag.dataset.load_bag_dataset`: recorded
   ``Transition`` messages, or transitions rebuilt from the raw topics);
2. put it into a :class:`klsac_core.agent.KLSAC` replay buffer, with the task's finite
   observation bounds (``task.observation_bounds``) as the normalisation box;
3. build the ALD dictionary over the stored ``(s, a)`` (Algorithm 1; Algorithm 2 line 2);
4. run ``steps`` scheduled updates: twin LS²BR critic solves (Eq. (19)) and the delayed
   actor/temperature updates (Eqs. (20)-(22)), all on the fixed data, no env step;
5. save a regular agent checkpoint (``ActorPolicy.from_checkpoint(DIR)`` loads its policy);
6. optionally evaluate it in simulation against a uniform-random policy on the same seeds.

The Gaussian-kernel critic is ``Q = w^T phi(s, a)`` with ``phi`` -> 0 away from the
dictionary atoms, so the value of actions far from the data falls to 0 instead of being
extrapolated upwards: with the task's positive rewards the actor is pulled towards the
recorded behaviour, which is what makes plain KLSAC usable on a fixed dataset.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .dataset import ACTION_DIM, DatasetReport, TransitionDataset, load_bag_dataset
from .errors import BagError, TaskMismatchError

__all__ = [
    "OfflineResult",
    "RandomPolicy",
    "train_offline",
    "evaluate_in_sim",
    "run_train",
    "run_export",
    "load_env_config_or_default",
    "load_klsac_config_or_default",
    "limit_blas_threads",
    "add_dataset_demonstrations",
]


@dataclass
class OfflineResult:
    """What :func:`train_offline` did."""

    transitions: int
    episodes: int
    dictionary_size: int
    critic_updates: int
    actor_updates: int
    seconds: float
    history: list[dict[str, float]] = field(default_factory=list)


class RandomPolicy:
    """Uniform actions in ``[-1, 1]^6`` (the baseline the offline policy must beat)."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        del obs, deterministic
        return self.rng.uniform(-1.0, 1.0, size=ACTION_DIM)


def limit_blas_threads(threads: int = 1) -> bool:
    """Set the OpenBLAS thread count of the loaded numpy at run time (what
    ``OPENBLAS_NUM_THREADS`` does at start-up): the critic's small dense solves are several
    times faster single-threaded on 2 cores. Returns whether a library took it."""
    import ctypes

    try:
        with open("/proc/self/maps") as maps:
            libs = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()})
    except OSError:
        return False
    done = False
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_",
                       "openblas_set_num_threads"):
            if hasattr(lib, symbol):
                getattr(lib, symbol)(int(threads))
                done = True
                break
    return done


def load_env_config_or_default(path: str | Path | None) -> Any:
    """``EnvConfig`` from ``path`` (``None``: the defaults, which ur5_sim_bridge's
    ``config/ur5_env.yaml`` states field for field; ``tests/sim/test_env_config.py``)."""
    from ur5_sim_bridge.envs.config import EnvConfig, load_env_config

    return EnvConfig() if path is None else load_env_config(path)


def load_klsac_config_or_default(path: str | Path | None) -> Any:
    """``KLSACConfig`` from ``path`` (``None`` or a missing default file: defaults)."""
    from klsac_core.config import KLSACConfig, load_config

    if path is None:
        return KLSACConfig()
    return load_config(path)


def train_offline(
    dataset: TransitionDataset,
    klsac_config: Any,
    *,
    obs_low: np.ndarray,
    obs_high: np.ndarray,
    steps: int,
    seed: int = 0,
    log_every: int = 0,
    bc_weight: float = 0.0,
    q_weight: float = 1.0,
    critic_every: int = 4,
) -> tuple[Any, OfflineResult]:
    """Train a fresh KLSAC agent on ``dataset`` only (see the module docstring).

    Two actor objectives:

    * ``bc_weight == 0`` (pure KLSAC): ``steps`` calls of ``KLSAC.update`` - critic solves
      (Eq. (19)) and the delayed actor step on ``J_pi`` (Eq. (20)), as online;
    * ``bc_weight > 0`` (behaviour-regularised, the TD3+BC form of Fujimoto & Gu 2021):
      ``steps`` actor steps on ``- q_weight * Q(s, pi(s)) / mean|Q| + bc_weight *
      |pi(s) - a_data|^2`` against the LS²BR critic (``min`` of the twins), which is
      re-solved (``KLSAC.update`` with its own actor step disabled) every ``critic_every``
      actor steps. The regulariser keeps the actor where the kernel critic has data.

    Args:
        dataset: the transitions (actions in ``[-1, 1]``).
        klsac_config: ``KLSACConfig``; its buffer must hold the whole dataset.
        obs_low / obs_high: finite observation bounds of the task.
        steps: updates (pure) or actor steps (regularised).
        seed: seeds every generator of the agent (and the regulariser's batches).
        log_every: keep statistics every this many steps (0: only the last).
        bc_weight / q_weight / critic_every: the regularised objective (see above).

    Returns:
        ``(agent, result)``.

    Raises:
        TaskMismatchError: dataset observation size differs from the bounds.
        BagError: empty dataset or one larger than the buffer.
    """
    import gymnasium as gym

    from klsac_core.agent import KLSAC

    if not len(dataset):
        raise BagError("no transitions to train on")
    if dataset.obs_dim != obs_low.shape[0]:
        raise TaskMismatchError(
            f"dataset observations are {dataset.obs_dim}-D, the task's are {obs_low.shape[0]}-D"
        )
    if len(dataset) > klsac_config.buffer.capacity:
        raise BagError(
            f"{len(dataset)} transitions exceed buffer.capacity={klsac_config.buffer.capacity}"
        )
    regularised = bc_weight > 0
    if regularised:
        from klsac_core.config import with_overrides

        klsac_config = with_overrides(klsac_config, {"actor": {"update_delay": 2**31 - 1}})
    obs_space = gym.spaces.Box(np.asarray(obs_low, np.float32), np.asarray(obs_high, np.float32))
    act_space = gym.spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
    agent = KLSAC(obs_space, act_space, config=klsac_config, seed=seed)
    lo, hi = obs_space.low.astype(np.float64), obs_space.high.astype(np.float64)
    t0 = time.perf_counter()
    for i in range(len(dataset)):
        agent.buffer.add(
            np.clip(dataset.observations[i], lo, hi), np.clip(dataset.actions[i], -1.0, 1.0),
            float(dataset.rewards[i]), np.clip(dataset.next_observations[i], lo, hi),
            bool(dataset.terminated[i]), bool(dataset.truncated[i]),
        )
    agent.env_steps = len(dataset)
    agent.episodes = dataset.num_episodes
    agent.build_dictionary()
    history: list[dict[str, float]] = []
    stats: Any = None
    step_fn = _RegularisedActor(agent, bc_weight, q_weight, seed) if regularised else None
    for k in range(steps):
        if step_fn is None:
            stats = agent.update()
            row = _stats_row(stats)
        else:
            if k % max(1, critic_every) == 0:
                stats = agent.update()
            row = {**_stats_row(stats), **step_fn.step()}
        if log_every and (k + 1) % log_every == 0:
            history.append(row)
    if steps and (not history or log_every == 0):
        history.append(row)
    result = OfflineResult(
        transitions=len(dataset), episodes=dataset.num_episodes,
        dictionary_size=len(agent.dictionary), critic_updates=agent.critic_updates,
        actor_updates=agent.actor_updates, seconds=time.perf_counter() - t0, history=history,
    )
    return agent, result


class _RegularisedActor:
    """Actor steps on ``- q_weight Q / mean|Q| + bc_weight |pi(s) - a|^2`` (TD3+BC form)."""

    def __init__(self, agent: Any, bc_weight: float, q_weight: float, seed: int) -> None:
        import torch

        self.torch = torch
        self.agent = agent
        self.bc_weight = float(bc_weight)
        self.q_weight = float(q_weight)
        self.rng = np.random.default_rng(seed + 1)
        n = len(agent.buffer)
        idx = agent.buffer.ordered_indices()
        self.obs = torch.as_tensor(agent.obs_normalizer.normalize(agent.buffer.obs[idx]), dtype=torch.float32)
        self.actions = torch.as_tensor(agent.buffer.action[idx], dtype=torch.float32)
        self.n = n
        self.batch = int(agent.config.actor.batch_size)

    def step(self) -> dict[str, float]:
        """One actor step (Eq. (20) with the Q term normalised, plus the BC term) and one
        temperature step (SAC's automatic tuning, as ``KLSAC`` does), so the soft value
        ``Q - alpha log pi`` the critic bootstraps from stays consistent."""
        torch, agent = self.torch, self.agent
        idx = torch.as_tensor(self.rng.integers(0, self.n, size=self.batch))
        obs = self.obs[idx]
        action, logp = agent.actor.sample(obs, agent.torch_generator)
        bc = ((action - self.actions[idx]) ** 2).mean()
        alpha = agent.log_alpha.detach().exp()
        loss = (alpha * logp).mean() + self.bc_weight * bc
        if self.q_weight > 0:
            q1, q2 = agent.q_values_torch(obs, action, agent.config.critic.actor_weights)
            q = torch.minimum(q1, q2)
            loss = loss - self.q_weight * q.mean() / q.abs().mean().detach().clamp_min(1e-6)
        agent.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        agent.actor_optimizer.step()
        agent.actor_updates += 1
        if agent.alpha_optimizer is not None:
            alpha_loss = -(agent.log_alpha * (logp.detach() + agent.target_entropy)).mean()
            agent.alpha_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            agent.alpha_optimizer.step()
        return {"actor_loss": float(loss.detach()), "bc_mse": float(bc.detach())}


def add_dataset_demonstrations(agent: Any, dataset: Any, *, pretrain: bool = True) -> dict[str, float]:
    """Demonstrations from a bag dataset into ``agent`` (``KLSAC.add_demonstration``: the
    replay buffer and the behaviour-cloning store, the recorded command as the label, e.g. a
    teleoperated or scripted-expert episode recorded on the cell or in ``sim_node``), then
    ``KLSAC.pretrain`` (dictionary + BC pre-training) when ``pretrain``.

    Observations are clipped to the agent's observation space (as ``train_offline`` does).

    Returns:
        ``{"episodes", "transitions", ...}`` plus what ``pretrain`` returned.

    Raises:
        TaskMismatchError: the dataset's observation size differs from the agent's.
        BagError: empty dataset.
    """
    if not len(dataset):
        raise BagError("no demonstration transitions in the bag(s)")
    if dataset.obs_dim != agent.obs_dim:
        raise TaskMismatchError(f"demonstrations are {dataset.obs_dim}-D, the task's observations {agent.obs_dim}-D")
    lo = agent.observation_space.low.astype(np.float64)
    hi = agent.observation_space.high.astype(np.float64)
    for i in range(len(dataset)):
        agent.add_demonstration(
            np.clip(dataset.observations[i], lo, hi), np.clip(dataset.actions[i], -1.0, 1.0),
            float(dataset.rewards[i]), np.clip(dataset.next_observations[i], lo, hi),
            bool(dataset.terminated[i]), bool(dataset.truncated[i]))
    out = {"episodes": float(dataset.num_episodes), "transitions": float(len(dataset))}
    if pretrain:
        out.update(agent.pretrain())
    return out


def _stats_row(stats: Any) -> dict[str, float]:
    return {
        "critic_updates": float(stats.critic_updates),
        "critic_residual": float(stats.critic_residual),
        "q_mean": float(stats.q_mean),
        "actor_loss": float(stats.actor_loss),
        "alpha": float(stats.alpha),
        "entropy": float(stats.entropy),
    }


def evaluate_in_sim(
    policy: Any, env_config: Any, *, obstacles: bool, episodes: int, seed: int = 10_000
) -> dict[str, float]:
    """Mean return / success rate of ``policy`` over ``episodes`` seeded episodes."""
    from klsac_core.training import evaluate
    from ur5_sim_bridge.envs import UR5GraspEnv

    env = UR5GraspEnv(env_config, obstacles=obstacles)
    try:
        stats = evaluate(env, policy, episodes, seed=seed, deterministic=True)
    finally:
        env.close()
    returns = np.array([s.episode_return for s in stats], dtype=np.float64)
    success = np.array([bool(s.success) for s in stats], dtype=np.float64)
    return {
        "episodes": float(episodes),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "success_rate": float(success.mean()),
        "collision_rate": float(np.mean([s.terminated and not s.success for s in stats])),
    }


def _obs_bounds(env_config: Any, obstacles: bool) -> tuple[np.ndarray, np.ndarray]:
    from ur5_sim_bridge.envs import task

    low, high = task.observation_bounds(env_config, obstacles)
    return np.asarray(low, np.float64), np.asarray(high, np.float64)


def _task_obstacles(task_name: str) -> bool | None:
    return {"auto": None, "grasp": False, "obstacles": True}[task_name]


def _dataset(
    bags: Sequence[str | Path], env_config: Any, source: str, task_name: str
) -> tuple[TransitionDataset, DatasetReport, bool]:
    obstacles = _task_obstacles(task_name)
    dataset, report = load_bag_dataset(bags, env_config=env_config, source=source, obstacles=obstacles)
    if not len(dataset):
        raise BagError("no transitions in " + ", ".join(map(str, bags)) + ": " + "; ".join(report.problems))
    from .dataset import expected_obs_dim

    inferred = dataset.obs_dim == expected_obs_dim(True)
    if dataset.obs_dim not in (expected_obs_dim(False), expected_obs_dim(True)):
        raise TaskMismatchError(f"dataset observations are {dataset.obs_dim}-D: not a KLSAC task")
    return dataset, report, inferred if obstacles is None else obstacles


def run_train(
    bags: Sequence[str | Path],
    *,
    config_path: str | Path | None,
    out: str | Path,
    steps: int,
    seed: int = 0,
    source: str = "auto",
    task_name: str = "auto",
    env_config_path: str | Path | None = None,
    eval_episodes: int = 0,
    overrides: dict[str, Any] | None = None,
    regulariser: dict[str, Any] | None = None,
) -> int:
    """CLI ``train``: dataset -> offline KLSAC -> checkpoint [-> evaluation]. Exit code 0.

    ``overrides`` (``{section: {field: value}}``) are applied on top of the KLSAC config
    (``config/bag.yaml`` ``train.klsac_overrides``: offline-specific choices);
    ``regulariser`` holds ``bc_weight``, ``q_weight``, ``critic_every`` (see
    :func:`train_offline`).
    """
    import torch

    torch.set_num_threads(1)
    limit_blas_threads(1)
    env_config = load_env_config_or_default(env_config_path)
    from klsac_core.config import with_overrides

    klsac_config = with_overrides(load_klsac_config_or_default(config_path), overrides or {})
    dataset, report, obstacles = _dataset(bags, env_config, source, task_name)
    print(f"dataset: {len(dataset)} transitions, {dataset.num_episodes} episodes, "
          f"{dataset.obs_dim}-D observations, source {report.source}", flush=True)
    for problem in report.problems:
        print(f"  problem: {problem}", flush=True)
    low, high = _obs_bounds(env_config, obstacles)
    opts = dict(regulariser or {})
    agent, result = train_offline(
        dataset, klsac_config, obs_low=low, obs_high=high, steps=steps, seed=seed,
        log_every=max(1, steps // 10), bc_weight=float(opts.get("bc_weight", 0.0)),
        q_weight=float(opts.get("q_weight", 1.0)), critic_every=int(opts.get("critic_every", 4)),
    )
    out_path = Path(out)
    agent.save(out_path)
    summary: dict[str, Any] = {
        "bags": [str(b) for b in bags], "dataset": report.to_dict(),
        "training": result.__dict__, "obstacles": obstacles, "seed": seed,
        "regulariser": dict(regulariser or {}),
    }
    print(f"trained: {result.critic_updates} critic / {result.actor_updates} actor updates, "
          f"{result.dictionary_size} atoms, {result.seconds:.1f} s -> {out_path}", flush=True)
    if eval_episodes > 0:
        from klsac_core.policy import ActorPolicy

        policy = ActorPolicy.from_checkpoint(out_path)
        trained = evaluate_in_sim(policy, env_config, obstacles=obstacles, episodes=eval_episodes)
        random = evaluate_in_sim(RandomPolicy(seed), env_config, obstacles=obstacles,
                                 episodes=eval_episodes)
        summary["evaluation"] = {"trained": trained, "random": random}
        print(f"evaluation over {eval_episodes} episodes: trained mean return "
              f"{trained['mean_return']:.1f} (success {trained['success_rate']:.0%}), random "
              f"{random['mean_return']:.1f} (success {random['success_rate']:.0%})", flush=True)
    (out_path.parent / f"{out_path.name}_offline.json").write_text(
        json.dumps(summary, indent=2, default=float)
    )
    return 0


def run_export(
    bags: Sequence[str | Path],
    output: str | Path,
    *,
    source: str = "auto",
    task_name: str = "auto",
    env_config_path: str | Path | None = None,
) -> int:
    """CLI ``dataset``: write the bags' transitions as an ``.npz`` (layout in ``dataset``)."""
    env_config = load_env_config_or_default(env_config_path)
    dataset, report, _obstacles = _dataset(bags, env_config, source, task_name)
    dataset.save(output)
    print(json.dumps(report.to_dict(), indent=2))
    print(f"wrote {len(dataset)} transitions to {output}")
    return 0
