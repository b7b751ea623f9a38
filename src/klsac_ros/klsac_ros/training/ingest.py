"""Ingestion of transitions: validation, per-worker sequence tracking, the hand-over queue,
and episode statistics (pure, thread-safe where noted; no ROS).

Data flow in ``trainer_node``::

    subscription callback (executor thread)          trainer thread
    ---------------------------------------          --------------
    record_from_msg -> TransitionValidator.check     IngestQueue.drain
                    -> SequenceTracker.accept         -> agent.observe / store
                    -> IngestQueue.put                -> EpisodeTracker.add

The callback never waits for the trainer thread: ``IngestQueue.put`` only appends to a
deque under a short lock. A rejected transition is counted by reason and never reaches
the replay buffer.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .conversions import TransitionRecord

__all__ = [
    "REJECT_REASONS",
    "EpisodeResult",
    "EpisodeTracker",
    "IngestQueue",
    "SequenceTracker",
    "TransitionValidator",
]

#: Reasons a transition is rejected (``TransitionValidator.check`` / ``SequenceTracker``).
REJECT_REASONS = (
    "unknown_worker",  # worker_id not configured, or not the worker of the topic it came on
    "obs_size",
    "action_size",
    "next_obs_size",
    "non_finite",  # NaN/inf in obs, action, next_obs or reward
    "action_range",  # |a| > 1 (actions are the actor's raw output in [-1, 1])
    "obs_range",  # obs / next_obs outside the declared observation bounds (plus the margin)
    "reward_range",  # reward outside what the task's reward can pay (plus the margin)
    "duplicate",  # seq already received from this worker
    "malformed",  # the message could not be read at all
)


@dataclass(frozen=True)
class TransitionValidator:
    """Static checks of one transition.

    Attributes:
        obs_dim / act_dim: expected sizes.
        workers: accepted worker ids (empty: any).
        action_tolerance: slack on the ``[-1, 1]`` action bound.
        obs_low / obs_high: declared observation bounds (None: not checked; infinite
            entries are not checked). A finite but absurd value (1e300) would otherwise set
            the normaliser's data-fitted bounds and make every action NaN.
        reward_low / reward_high: what the task's reward can pay (None: not checked).
        margin: slack on both ranges, as a fraction of their width (finite-width dims).
    """

    obs_dim: int
    act_dim: int
    workers: frozenset[str] = frozenset()
    action_tolerance: float = 1e-6
    obs_low: np.ndarray | None = None
    obs_high: np.ndarray | None = None
    reward_low: float | None = None
    reward_high: float | None = None
    margin: float = 0.1

    def __post_init__(self) -> None:
        if (self.obs_low is None) != (self.obs_high is None):
            raise ValueError("obs_low / obs_high: give both or neither")
        if self.obs_low is not None and self.obs_high is not None:
            low = np.asarray(self.obs_low, dtype=np.float64).ravel()
            high = np.asarray(self.obs_high, dtype=np.float64).ravel()
            if low.shape != (self.obs_dim,) or high.shape != (self.obs_dim,) or np.any(low > high):
                raise ValueError(f"obs_low / obs_high: expected {self.obs_dim} bounds with low <= high")
            slack = np.where(np.isfinite(high - low), self.margin * (high - low), 0.0)
            object.__setattr__(self, "obs_low", low - slack)
            object.__setattr__(self, "obs_high", high + slack)
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin: must be a finite number >= 0, got {self.margin!r}")

    def check(self, rec: TransitionRecord, topic_worker: str | None = None) -> str | None:
        """Reject reason (one of :data:`REJECT_REASONS`) or None when the transition is fine.

        Args:
            rec: the transition.
            topic_worker: worker whose topic it arrived on (None: not checked).
        """
        if (self.workers and rec.worker_id not in self.workers) or (
            topic_worker is not None and rec.worker_id != topic_worker
        ):
            return "unknown_worker"
        if rec.obs.shape != (self.obs_dim,):
            return "obs_size"
        if rec.action.shape != (self.act_dim,):
            return "action_size"
        if rec.next_obs.shape != (self.obs_dim,):
            return "next_obs_size"
        values = np.concatenate((rec.obs, rec.action, rec.next_obs))
        if not (math.isfinite(rec.reward) and np.isfinite(values).all()):
            return "non_finite"
        if np.abs(rec.action).max() > 1.0 + self.action_tolerance:
            return "action_range"
        if self.obs_low is not None and self.obs_high is not None:
            for x in (rec.obs, rec.next_obs):
                if np.any(x < self.obs_low) or np.any(x > self.obs_high):
                    return "obs_range"
        if self.reward_low is not None and self.reward_high is not None:
            slack = self.margin * (self.reward_high - self.reward_low)
            if not self.reward_low - slack <= rec.reward <= self.reward_high + slack:
                return "reward_range"
        return None


@dataclass
class _WorkerSeq:
    next_seq: int = 0
    received: int = 0
    lost: int = 0
    restarts: int = 0
    session: int = 0


@dataclass(frozen=True)
class SeqVerdict:
    """Outcome of :meth:`SequenceTracker.accept`.

    Attributes:
        accepted: store the transition.
        lost: transitions skipped just before this one (``seq`` jumped ahead).
        restarted: the worker restarted its counter (``seq == 0`` after others).
    """

    accepted: bool
    lost: int = 0
    restarted: bool = False


class SequenceTracker:
    """Per-worker ``seq`` bookkeeping: counts received, lost (gaps) and duplicate transitions.

    A transition with ``seq`` below the next expected one is a duplicate and rejected. A
    new ``session`` (the worker process's random id) means the worker restarted: its
    counter starts again (a replayed ``seq 0`` of the same session stays a duplicate).
    Session 0 (unknown: old bags, old workers) keeps the older rule, ``seq == 0`` below
    the expected one = a restart. A jump
    ahead means transitions were lost in between (e.g. while the trainer was down between
    its last checkpoint and a restart): they are counted, the transition is accepted.
    Not thread-safe (one caller: the subscription callbacks of one executor thread, or
    guard it).
    """

    def __init__(self, state: Mapping[str, int] | None = None, sessions: Mapping[str, int] | None = None) -> None:
        self._w: dict[str, _WorkerSeq] = {}
        for worker, next_seq in (state or {}).items():
            self._w[worker] = _WorkerSeq(next_seq=int(next_seq))
        for worker, session in (sessions or {}).items():
            self._w.setdefault(worker, _WorkerSeq()).session = int(session)

    def accept(self, worker: str, seq: int, session: int = 0) -> SeqVerdict:
        w = self._w.setdefault(worker, _WorkerSeq())
        if session and w.session and session != w.session:  # the worker process restarted
            w.session = session
            w.restarts += 1
            # it numbers from 0 or continues from the trainer's count: either way the gap
            # to where it starts is what never arrived
            lost = seq - w.next_seq if seq >= w.next_seq else seq
            w.lost += lost
            w.next_seq = seq + 1
            w.received += 1
            return SeqVerdict(True, lost, True)
        if session and not w.session:
            w.session = session
        if seq < w.next_seq:
            if seq == 0 and not session:
                w.restarts += 1
                w.next_seq = 1
                w.received += 1
                return SeqVerdict(True, 0, True)
            return SeqVerdict(False)
        lost = seq - w.next_seq
        w.lost += lost
        w.next_seq = seq + 1
        w.received += 1
        return SeqVerdict(True, lost)

    def next_seq(self) -> dict[str, int]:
        """``worker -> next expected seq``."""
        return {k: v.next_seq for k, v in self._w.items()}

    def sessions(self) -> dict[str, int]:
        """``worker -> its current session`` (known ones only)."""
        return {k: v.session for k, v in self._w.items() if v.session}

    def received(self) -> dict[str, int]:
        return {k: v.received for k, v in self._w.items()}

    def lost(self) -> dict[str, int]:
        return {k: v.lost for k, v in self._w.items()}


class IngestQueue:
    """Unbounded FIFO hand-over from the subscription callbacks to the trainer thread.

    Thread-safe. ``put`` never blocks on the consumer; ``wait`` lets the trainer thread
    sleep until data arrives. The length is reported as the trainer's backlog.
    """

    def __init__(self) -> None:
        self._q: deque[TransitionRecord] = deque()
        self._cv = threading.Condition(threading.Lock())
        self.put_count = 0

    def put(self, rec: TransitionRecord) -> None:
        with self._cv:
            self._q.append(rec)
            self.put_count += 1
            self._cv.notify()

    def drain(self, max_items: int | None = None) -> list[TransitionRecord]:
        """Take up to ``max_items`` (all if None), oldest first."""
        with self._cv:
            n = len(self._q) if max_items is None else min(max_items, len(self._q))
            return [self._q.popleft() for _ in range(n)]

    def wait(self, timeout: float) -> bool:
        """Block until the queue is non-empty or ``timeout`` [s] passed; True if non-empty."""
        with self._cv:
            if not self._q:
                self._cv.wait(timeout)
            return bool(self._q)

    def notify(self) -> None:
        """Wake a waiting consumer (used on shutdown)."""
        with self._cv:
            self._cv.notify_all()

    def __len__(self) -> int:
        return len(self._q)


@dataclass(frozen=True)
class EpisodeResult:
    """One finished episode of one worker.

    Attributes:
        worker_id / episode / seed: identity.
        episode_return: sum of the rewards.
        length: transitions.
        success: the task's success test held at some step (as ``klsac_core.training``).
        final_success: it held at the last step.
        terminated: the episode ended by the task (collision / success), not the time limit.
        complete: every transition of the episode reached the trainer (no gap, started at
            step 0).
        policy_version: actor version that chose the last action.
        metrics: task metrics of the final state (e.g. the final distances).
    """

    worker_id: str
    episode: int
    seed: int
    episode_return: float
    length: int
    success: bool
    final_success: bool
    terminated: bool
    complete: bool
    policy_version: int
    metrics: Mapping[str, float] = field(default_factory=dict)


@dataclass
class _Open:
    episode: int
    seed: int
    ret: float = 0.0
    length: int = 0
    success: bool = False
    complete: bool = True
    next_step: int = 0


@dataclass
class EpisodeTracker:
    """Accumulates returns and success per worker episode (trainer thread).

    Attributes:
        window: recent episodes kept for the running means of the diagnostics.
        metrics: task metrics of an episode's last transition (running means are reported
            as ``<name>_mean``).
    """

    window: int = 20
    metrics: Callable[[TransitionRecord], Mapping[str, float]] | None = None
    episodes: int = 0
    history: list[EpisodeResult] = field(default_factory=list)
    _open: dict[str, _Open] = field(default_factory=dict)

    def add(self, rec: TransitionRecord) -> EpisodeResult | None:
        """Account one transition; returns the episode result when it ends the episode."""
        cur = self._open.get(rec.worker_id)
        if cur is None or cur.episode != rec.episode:
            cur = _Open(rec.episode, rec.episode_seed)
            cur.complete = rec.step == 0
            cur.next_step = rec.step
            self._open[rec.worker_id] = cur
        if rec.step != cur.next_step:
            cur.complete = False
        cur.next_step = rec.step + 1
        cur.ret += rec.reward
        cur.length += 1
        cur.success = cur.success or rec.success
        if not rec.done:
            return None
        del self._open[rec.worker_id]
        res = EpisodeResult(
            worker_id=rec.worker_id,
            episode=rec.episode,
            seed=cur.seed,
            episode_return=cur.ret,
            length=cur.length,
            success=cur.success,
            final_success=rec.success,
            terminated=rec.terminated,
            complete=cur.complete,
            policy_version=rec.policy_version,
            metrics=dict(self.metrics(rec)) if self.metrics is not None else {},
        )
        self.episodes += 1
        self.history.append(res)
        return res

    def recent(self, n: int | None = None) -> list[EpisodeResult]:
        return self.history[-(n or self.window) :]

    def summary(self) -> dict[str, float]:
        """Running means over the last ``window`` episodes (NaN when none)."""
        recent = self.recent()
        if not recent:
            return {"return_mean": math.nan, "success_rate": math.nan, "length_mean": math.nan}
        out = {
            "return_mean": float(np.mean([r.episode_return for r in recent])),
            "success_rate": float(np.mean([r.success for r in recent])),
            "length_mean": float(np.mean([r.length for r in recent])),
        }
        for key in recent[-1].metrics:
            out[f"{key}_mean"] = float(np.mean([r.metrics.get(key, math.nan) for r in recent]))
        return out

    # -- persistence (JSON-able) ---------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "history": [r.__dict__ for r in self.history],
        }

    @classmethod
    def from_state(
        cls,
        state: Mapping[str, Any],
        window: int = 20,
        metrics: Callable[[TransitionRecord], Mapping[str, float]] | None = None,
    ) -> EpisodeTracker:
        out = cls(window=window, metrics=metrics)
        out.episodes = int(state.get("episodes", 0))
        out.history = [EpisodeResult(**r) for r in state.get("history", [])]
        return out


def count_by(keys: Iterable[str]) -> dict[str, int]:
    """Zero counters for ``keys``."""
    return {k: 0 for k in keys}
