"""Per-run episode log, written atomically together with a model checkpoint.

Layout of one run directory (``<runs_dir>/<task>/<algo>/seed_<s>/``)::

    log.json          # this module: status, counters, per-episode columns, checkpoint name
    ckpt_0000200/     # the adapter's model state after episode 200 (see ``runner``)

Commit protocol (``runner.RunContext.commit``): the adapter writes ``ckpt_<n>.tmp/``,
which is renamed to ``ckpt_<n>/``; then ``log.json`` naming it is replaced atomically;
then older checkpoints are deleted. A crash at any point leaves a ``log.json`` whose
episodes match the checkpoint it names, so a rerun resumes exactly from there.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from klsac_bench.errors import RunLogError

__all__ = [
    "EPISODE_FIELDS",
    "EpisodeRecord",
    "RunLog",
    "atomic_write_text",
    "episode_record_from_info",
]

LOG_FORMAT = 1


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished training episode.

    Attributes:
        episode: 1-based episode number within the run.
        ret: undiscounted episode return.
        length: environment steps of the episode.
        dist_object_gripper: ``info["dist_object_gripper"]`` at the last step.
        dist_object_target: ``info["dist_object_target"]`` at the last step.
        success: ``info["success"]`` at the last step.
        grasped: ``info["grasped"]`` at the last step.
        collision: ``info["collision"]`` at any step (the env terminates on it).
        truncated: ended by the time limit (not by termination).
        env_steps: cumulative environment steps of the run after this episode.
        wall_time: cumulative wall-clock seconds of the run after this episode.
    """

    episode: int
    ret: float
    length: int
    dist_object_gripper: float
    dist_object_target: float
    success: bool
    grasped: bool
    collision: bool
    truncated: bool
    env_steps: int
    wall_time: float


EPISODE_FIELDS: tuple[str, ...] = tuple(EpisodeRecord.__dataclass_fields__)


def _info_float(info: Mapping[str, Any], key: str) -> float:
    value = info.get(key, math.nan)
    try:
        return float(np.asarray(value, dtype=float).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        return math.nan


def episode_record_from_info(
    *,
    episode: int,
    ret: float,
    length: int,
    info: Mapping[str, Any],
    truncated: bool,
    collision_seen: bool,
    env_steps: int,
    wall_time: float,
) -> EpisodeRecord:
    """Build a record from the ``info`` of the last step of an episode."""
    return EpisodeRecord(
        episode=int(episode),
        ret=float(ret),
        length=int(length),
        dist_object_gripper=_info_float(info, "dist_object_gripper"),
        dist_object_target=_info_float(info, "dist_object_target"),
        success=bool(info.get("success", False)),
        grasped=bool(info.get("grasped", False)),
        collision=bool(collision_seen or info.get("collision", False)),
        truncated=bool(truncated),
        env_steps=int(env_steps),
        wall_time=float(wall_time),
    )


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see either the old or the new file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _json_float(x: float) -> float | None:
    return None if not math.isfinite(x) else x


@dataclass
class RunLog:
    """Episode log and status of one (algo, task, seed) run.

    Attributes:
        algo, task, seed: identity of the run.
        target_episodes: the budget the run was last started with.
        episodes: finished episodes, in order.
        checkpoint: name of the checkpoint directory matching ``episodes`` (or ``None``).
        wall_time: cumulative wall-clock seconds at the checkpoint.
        evaluation: results of the transfer check (filled after training).
        meta: free-form details (library versions, hyperparameters actually used).
    """

    algo: str
    task: str
    seed: int
    target_episodes: int
    episodes: list[EpisodeRecord] = field(default_factory=list)
    checkpoint: str | None = None
    wall_time: float = 0.0
    evaluation: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_episodes(self) -> int:
        return len(self.episodes)

    @property
    def env_steps(self) -> int:
        return self.episodes[-1].env_steps if self.episodes else 0

    @property
    def finished(self) -> bool:
        return self.n_episodes >= self.target_episodes

    def column(self, name: str) -> np.ndarray:
        """One per-episode field as an array (floats; bools as 0/1)."""
        if name not in EPISODE_FIELDS:
            raise KeyError(name)
        return np.asarray([getattr(r, name) for r in self.episodes], dtype=float)

    def to_dict(self) -> dict[str, Any]:
        cols: dict[str, list[Any]] = {k: [] for k in EPISODE_FIELDS}
        for r in self.episodes:
            for k, v in asdict(r).items():
                cols[k].append(_json_float(v) if isinstance(v, float) else v)
        return {
            "format": LOG_FORMAT,
            "algo": self.algo,
            "task": self.task,
            "seed": self.seed,
            "target_episodes": self.target_episodes,
            "status": "done" if self.finished else "running",
            "n_episodes": self.n_episodes,
            "env_steps": self.env_steps,
            "wall_time": self.wall_time,
            "checkpoint": self.checkpoint,
            "evaluation": self.evaluation,
            "meta": self.meta,
            "episodes": cols,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunLog:
        try:
            if data.get("format") != LOG_FORMAT:
                raise RunLogError(f"unsupported log format {data.get('format')!r}")
            cols = data["episodes"]
            n = len(cols["episode"])
            if any(len(cols[k]) != n for k in EPISODE_FIELDS):
                raise RunLogError("episode columns have different lengths")
            recs = []
            for i in range(n):
                row = {k: cols[k][i] for k in EPISODE_FIELDS}
                for k in ("ret", "dist_object_gripper", "dist_object_target", "wall_time"):
                    row[k] = math.nan if row[k] is None else float(row[k])
                recs.append(EpisodeRecord(**row))
            return cls(
                algo=str(data["algo"]),
                task=str(data["task"]),
                seed=int(data["seed"]),
                target_episodes=int(data["target_episodes"]),
                episodes=recs,
                checkpoint=data.get("checkpoint"),
                wall_time=float(data.get("wall_time", 0.0)),
                evaluation=dict(data.get("evaluation") or {}),
                meta=dict(data.get("meta") or {}),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise RunLogError(f"malformed run log: {err!r}") from err

    def save(self, path: Path) -> None:
        """Atomically replace ``path`` with this log."""
        atomic_write_text(path, json.dumps(self.to_dict(), separators=(",", ":")))

    @classmethod
    def load(cls, path: Path) -> RunLog:
        """Read a log written by :meth:`save`.

        Raises:
            RunLogError: if the file is unreadable or malformed.
        """
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise RunLogError(f"cannot read run log {path}: {err}") from err
        try:
            return cls.from_dict(data)
        except RunLogError as err:
            raise RunLogError(f"{path}: {err}") from err

    def truncate(self, n: int) -> None:
        del self.episodes[n:]

    def records(self) -> Sequence[EpisodeRecord]:
        return tuple(self.episodes)
