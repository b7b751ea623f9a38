"""State shared between the runner and an algorithm adapter during one run.

The adapter calls :meth:`RunContext.episode_done` for every finished training episode and,
whenever :meth:`RunContext.checkpoint_due` says so, :meth:`RunContext.commit` with a
function that writes its model state into a directory. The context owns the log, the
counters (env steps, wall time) and the on-disk commit protocol described in
:mod:`klsac_bench.episode_log`.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from klsac_bench.episode_log import RunLog, episode_record_from_info

__all__ = ["LOG_NAME", "InjectedCrash", "RunContext", "resume_seed"]

LOG_NAME = "log.json"
_CKPT_PREFIX = "ckpt_"


class InjectedCrash(RuntimeError):
    """Raised by :meth:`RunContext.episode_done` when ``crash_after`` is reached (tests)."""


def resume_seed(seed: int, episodes_done: int) -> int:
    """Env seed of the first reset of a run: ``seed`` when fresh (the same for every
    algorithm, as SB3 seeds its env with ``seed``), else derived from ``(seed, done)``."""
    if episodes_done == 0:
        return int(seed)
    return int(np.random.SeedSequence([seed, episodes_done]).generate_state(1)[0])


class RunContext:
    """Bookkeeping of one (algo, task, seed) run.

    Args:
        log: the run's log (fresh or loaded from the last checkpoint).
        run_dir: the run directory.
        checkpoint_every: episodes between commits (a commit also happens at the budget).
        progress: called with the number of newly finished episodes.
        crash_after: raise :class:`InjectedCrash` once the log holds this many episodes
            (simulates a kill between checkpoints in the resume tests).
    """

    def __init__(
        self,
        log: RunLog,
        run_dir: Path,
        checkpoint_every: int,
        progress: Callable[[int], None] | None = None,
        crash_after: int | None = None,
    ) -> None:
        self.log = log
        self.run_dir = Path(run_dir)
        self.checkpoint_every = checkpoint_every
        self._progress = progress
        self._crash_after = crash_after
        self._committed = log.n_episodes
        self._t0 = time.perf_counter() - log.wall_time
        self._env_steps = log.env_steps

    # -- counters ---------------------------------------------------------------------------
    @property
    def seed(self) -> int:
        return self.log.seed

    @property
    def finished(self) -> bool:
        return self.log.finished

    @property
    def remaining(self) -> int:
        return max(0, self.log.target_episodes - self.log.n_episodes)

    def wall_time(self) -> float:
        return time.perf_counter() - self._t0

    def first_reset_seed(self) -> int:
        return resume_seed(self.log.seed, self.log.n_episodes)

    # -- episodes ---------------------------------------------------------------------------
    def episode_done(
        self,
        ret: float,
        length: int,
        info: Mapping[str, Any],
        truncated: bool,
        collision_seen: bool = False,
    ) -> None:
        """Record one finished training episode (``info`` of its last step)."""
        self._env_steps += int(length)
        rec = episode_record_from_info(
            episode=self.log.n_episodes + 1,
            ret=ret,
            length=length,
            info=info,
            truncated=truncated,
            collision_seen=collision_seen,
            env_steps=self._env_steps,
            wall_time=self.wall_time(),
        )
        self.log.episodes.append(rec)
        if self._progress is not None:
            self._progress(1)
        if self._crash_after is not None and self.log.n_episodes >= self._crash_after:
            raise InjectedCrash(f"injected crash after {self.log.n_episodes} episodes")

    def checkpoint_due(self) -> bool:
        n = self.log.n_episodes
        if n == self._committed:
            return False
        return self.finished or n % self.checkpoint_every == 0

    # -- commit -----------------------------------------------------------------------------
    def commit(self, save: Callable[[Path], None]) -> None:
        """Write the model with ``save(dir)`` and the matching log, atomically (see module doc)."""
        n = self.log.n_episodes
        name = f"{_CKPT_PREFIX}{n:07d}"
        final = self.run_dir / name
        tmp = self.run_dir / f"{name}.tmp"
        for d in (tmp, final):
            if d.exists():
                shutil.rmtree(d)
        tmp.mkdir(parents=True)
        save(tmp)
        tmp.rename(final)
        self.log.checkpoint = name
        self.log.wall_time = self.wall_time()
        self.log.save(self.run_dir / LOG_NAME)
        self._committed = n
        for old in self.run_dir.glob(f"{_CKPT_PREFIX}*"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)

    def save_log(self) -> None:
        """Rewrite the log alone (evaluation results after training)."""
        self.log.save(self.run_dir / LOG_NAME)

    def checkpoint_dir(self) -> Path | None:
        return None if self.log.checkpoint is None else self.run_dir / self.log.checkpoint
