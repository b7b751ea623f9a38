"""Typed configuration of the comparison benchmark, loaded from YAML (``config/bench.yaml``).

Every section is a frozen dataclass validated in ``__post_init__``; a bad value raises
:class:`~klsac_bench.errors.BenchConfigError` whose message starts with the dotted
key (``window.before``). Unknown keys are rejected, so a typo cannot be silently ignored.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml

from klsac_bench.errors import BenchConfigError

__all__ = [
    "AlgoSpec",
    "BenchConfig",
    "TaskSpec",
    "TransferSpec",
    "WindowSpec",
    "load_bench_config",
    "bench_config_from_dict",
]

AlgoKind = Literal["klsac", "sb3", "expert", "random", "placeholder"]
_ALGO_KINDS: tuple[str, ...] = ("klsac", "sb3", "expert", "random", "placeholder")
_SB3_CLASSES: tuple[str, ...] = ("SAC", "TD3", "DDPG")


def _fail(key: str, message: str) -> None:
    raise BenchConfigError(f"{key}: {message}")


def _check_int(key: str, value: Any, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        _fail(key, f"must be an integer, got {value!r}")
    if value < minimum:
        _fail(key, f"must be >= {minimum}, got {value!r}")


def _check_keys(key: str, data: Mapping[str, Any], allowed: set[str]) -> None:
    if not isinstance(data, Mapping):
        _fail(key, f"must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        prefix = f"{key}." if key else ""
        _fail(f"{prefix}{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


@dataclass(frozen=True)
class TaskSpec:
    """One task of the comparison.

    Attributes:
        name: short slug used in paths, tables and plot titles (``grasp``).
        env_id: gymnasium id (``klsac/UR5Grasp-v0``).
        label: human-readable title (defaults to ``name``).
        kwargs: keyword arguments for ``gymnasium.make``.
    """

    name: str
    env_id: str
    label: str = ""
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            _fail("tasks.name", f"must be a non-empty slug, got {self.name!r}")
        if not self.env_id:
            _fail(f"tasks.{self.name}.env_id", "must be non-empty")
        if not self.label:
            object.__setattr__(self, "label", self.name)


@dataclass(frozen=True)
class AlgoSpec:
    """One algorithm (or reference policy) of the comparison.

    Attributes:
        name: slug used in paths and as the table column key (``sac_utd10``).
        kind: ``klsac`` (ours), ``sb3`` (a stable-baselines3 class), ``expert`` (the
            env's scripted expert), ``random`` (uniform actions) or ``placeholder`` (a
            column that is reported as not run, e.g. BMPO, which SB3 does not ship).
        label: column title (defaults to ``name``).
        sb3_class: ``SAC``, ``TD3`` or ``DDPG`` (``kind: sb3`` only).
        kwargs: hyperparameter overrides; empty means the library defaults. For ``klsac``
            a nested mapping in the layout of ``config/klsac.yaml``.
        note: free text shown under the table (why a placeholder is empty, etc.).
    """

    name: str
    kind: AlgoKind
    label: str = ""
    sb3_class: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    note: str = ""

    def __post_init__(self) -> None:
        key = f"algorithms.{self.name}"
        if self.kind not in _ALGO_KINDS:
            _fail(f"{key}.kind", f"must be one of {_ALGO_KINDS}, got {self.kind!r}")
        if self.kind == "sb3":
            if self.sb3_class not in _SB3_CLASSES:
                _fail(f"{key}.sb3_class", f"must be one of {_SB3_CLASSES}, got {self.sb3_class!r}")
        elif self.sb3_class is not None:
            _fail(f"{key}.sb3_class", "only allowed with kind: sb3")
        if not isinstance(self.kwargs, dict):
            _fail(f"{key}.kwargs", "must be a mapping")
        if not self.label:
            object.__setattr__(self, "label", self.name)

    @property
    def is_reference(self) -> bool:
        """Stationary policies (no learning): evaluated over ``reference_episodes``."""
        return self.kind in ("expert", "random")

    @property
    def runnable(self) -> bool:
        return self.kind != "placeholder"


@dataclass(frozen=True)
class WindowSpec:
    """Episode window around a checkpoint episode ``E`` (1-based episode numbers).

    The window is ``[E - before, E + after - 1]``: with the defaults (10, 10) and
    ``E = 2000`` that is episodes 1990..2009, i.e. 20 episodes centred on ``E``. The
    paper's wording ("20 episodes before and after") read as 40 episodes is
    ``before: 20, after: 20``.
    """

    before: int = 10
    after: int = 10

    def __post_init__(self) -> None:
        _check_int("window.before", self.before, 0)
        _check_int("window.after", self.after, 0)
        if self.before + self.after < 1:
            _fail("window", "before + after must be >= 1")

    def bounds(self, episode: int) -> tuple[int, int]:
        """Inclusive 1-based bounds ``(first, last)`` of the window around ``episode``."""
        return episode - self.before, episode + self.after - 1

    @property
    def size(self) -> int:
        return self.before + self.after


@dataclass(frozen=True)
class TransferSpec:
    """Sim-to-"real" check of Section 4.3: object position from the perception pipeline.

    Attributes:
        enabled: run the check after training each (algo, task, seed).
        episodes: evaluation episodes per run and observation source (ground truth and
            perception run on the same env seeds).
        seed_offset: evaluation env seeds are ``seed_offset + 1000 * seed + i``.
        source: ``perception`` (``perception`` package on ``env.render_rgbd()``) or
            ``ground_truth`` (the wrapper feeds the true object position back, for
            testing the plumbing).
        perception: keyword arguments for the perception localiser.
        deterministic: act with the policy mean (SAC/KLSAC) during evaluation.
    """

    enabled: bool = True
    episodes: int = 20
    seed_offset: int = 100_000
    source: Literal["perception", "ground_truth"] = "perception"
    perception: dict[str, Any] = field(default_factory=dict)
    deterministic: bool = True

    def __post_init__(self) -> None:
        _check_int("transfer.episodes", self.episodes, 1)
        _check_int("transfer.seed_offset", self.seed_offset, 0)
        if self.source not in ("perception", "ground_truth"):
            _fail("transfer.source", f"must be perception or ground_truth, got {self.source!r}")


@dataclass(frozen=True)
class BenchConfig:
    """The whole comparison.

    Attributes:
        name: run name (recorded in the results).
        runs_dir: where per-run episode logs and model checkpoints go (large, not
            committed); relative paths are relative to the current directory.
        env_imports: modules imported in every worker before ``gymnasium.make`` (they
            register the env ids).
        tasks: the tasks.
        algorithms: the algorithms and reference policies, in table column order.
        seeds: training seeds, identical for every algorithm.
        episodes: training-episode budget per (algo, task, seed), identical for all.
        episode_steps: episode length limit (the paper: 20).
        reference_episodes: episodes per seed for the stationary reference policies.
        checkpoints: checkpoint episodes of the tables (dropped when beyond the budget).
        window: the averaging window around each checkpoint episode.
        std_ddof: delta degrees of freedom of the std over seeds (0 = population std).
        checkpoint_every: episodes between model checkpoints + log writes.
        workers: parallel worker processes (``null`` = available cores, 0 = in-process).
        torch_threads: ``torch.set_num_threads`` in every worker.
        plot_smooth: moving-average width (episodes) of the learning curves.
        transfer: the perception transfer check.
    """

    tasks: tuple[TaskSpec, ...]
    algorithms: tuple[AlgoSpec, ...]
    name: str = "comparison"
    runs_dir: str = "runs/bench"
    env_imports: tuple[str, ...] = ("ur5_sim_bridge.envs",)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    episodes: int = 2010
    episode_steps: int = 20
    reference_episodes: int = 100
    checkpoints: tuple[int, ...] = (2000, 12000)
    window: WindowSpec = field(default_factory=WindowSpec)
    std_ddof: int = 0
    checkpoint_every: int = 100
    workers: int | None = None
    torch_threads: int = 1
    plot_smooth: int = 50
    transfer: TransferSpec = field(default_factory=TransferSpec)

    def __post_init__(self) -> None:
        if not self.tasks:
            _fail("tasks", "must list at least one task")
        if not self.algorithms:
            _fail("algorithms", "must list at least one algorithm")
        for key, items in (("tasks", self.tasks), ("algorithms", self.algorithms)):
            names = [x.name for x in items]
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                _fail(key, f"duplicate names {sorted(dup)}")
        if not self.seeds:
            _fail("seeds", "must list at least one seed")
        for s in self.seeds:
            _check_int("seeds", s, 0)
        if len(set(self.seeds)) != len(self.seeds):
            _fail("seeds", "must be distinct")
        _check_int("episodes", self.episodes, 1)
        _check_int("episode_steps", self.episode_steps, 1)
        _check_int("reference_episodes", self.reference_episodes, 1)
        for c in self.checkpoints:
            _check_int("checkpoints", c, 1)
        _check_int("std_ddof", self.std_ddof, 0)
        _check_int("checkpoint_every", self.checkpoint_every, 1)
        if self.workers is not None:
            _check_int("workers", self.workers, 0)
        _check_int("torch_threads", self.torch_threads, 1)
        _check_int("plot_smooth", self.plot_smooth, 1)

    @property
    def n_workers(self) -> int:
        """Resolved worker count (``workers: null`` = cores this process may use)."""
        if self.workers is not None:
            return self.workers
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # pragma: no cover - non-Linux
            return max(1, os.cpu_count() or 1)

    def algo(self, name: str) -> AlgoSpec:
        for a in self.algorithms:
            if a.name == name:
                return a
        raise KeyError(name)

    def task(self, name: str) -> TaskSpec:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    def budget(self, algo: AlgoSpec) -> int:
        """Episode budget of one run of ``algo``."""
        return self.reference_episodes if algo.is_reference else self.episodes

    def reached_checkpoints(self) -> tuple[int, ...]:
        """Checkpoints whose full window fits inside the training budget."""
        return tuple(c for c in self.checkpoints if self.window.bounds(c)[1] <= self.episodes
                     and self.window.bounds(c)[0] >= 1)

    def with_overrides(self, **changes: Any) -> BenchConfig:
        return replace(self, **changes)


_TOP_KEYS = {
    "name", "runs_dir", "env_imports", "tasks", "algorithms", "seeds", "episodes",
    "episode_steps", "reference_episodes", "checkpoints", "window", "std_ddof",
    "checkpoint_every", "workers", "torch_threads", "plot_smooth", "transfer",
}
_TASK_KEYS = {"name", "env_id", "label", "kwargs"}
_ALGO_KEYS = {"kind", "label", "sb3_class", "kwargs", "note"}


def bench_config_from_dict(data: Mapping[str, Any]) -> BenchConfig:
    """Build a :class:`BenchConfig` from a plain mapping (the ``bench`` YAML section).

    Raises:
        BenchConfigError: on unknown keys or invalid values.
    """
    _check_keys("", data, _TOP_KEYS)
    kw: dict[str, Any] = {k: v for k, v in data.items() if k not in ("tasks", "algorithms")}
    tasks_raw = data.get("tasks") or []
    if not isinstance(tasks_raw, list):
        _fail("tasks", "must be a list")
    tasks = []
    for i, t in enumerate(tasks_raw):
        _check_keys(f"tasks[{i}]", t, _TASK_KEYS)
        tasks.append(TaskSpec(**{**t, "kwargs": dict(t.get("kwargs") or {})}))
    algos_raw = data.get("algorithms") or {}
    if not isinstance(algos_raw, Mapping):
        _fail("algorithms", "must be a mapping name -> spec")
    algos = []
    for name, a in algos_raw.items():
        _check_keys(f"algorithms.{name}", a, _ALGO_KEYS)
        if "kind" not in a:
            _fail(f"algorithms.{name}.kind", "is required")
        algos.append(AlgoSpec(name=str(name), **{**a, "kwargs": dict(a.get("kwargs") or {})}))
    for key in ("seeds", "checkpoints", "env_imports"):
        if key in kw:
            if not isinstance(kw[key], list | tuple):
                _fail(key, "must be a list")
            kw[key] = tuple(kw[key])
    if "window" in kw:
        _check_keys("window", kw["window"], {"before", "after"})
        kw["window"] = WindowSpec(**kw["window"])
    if "transfer" in kw:
        _check_keys("transfer", kw["transfer"], set(TransferSpec.__dataclass_fields__))
        kw["transfer"] = TransferSpec(**kw["transfer"])
    return BenchConfig(tasks=tuple(tasks), algorithms=tuple(algos), **kw)


def load_bench_config(path: str | Path) -> BenchConfig:
    """Load ``path`` (top-level key ``bench``, or the bare mapping).

    Raises:
        BenchConfigError: when the file is unreadable or invalid.
    """
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise BenchConfigError(f"cannot read {path}: {err}") from err
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise BenchConfigError(f"{path}: invalid YAML: {err}") from err
    if isinstance(data, Mapping) and "bench" in data:
        data = data["bench"]
    return bench_config_from_dict(data)
