"""The trainer thread: Algorithm 2 on its own schedule, fed by the ingestion queue (no ROS).

Each round the thread drains the :class:`~klsac_ros.training.ingest.IngestQueue` and hands
every transition to :meth:`klsac_core.agent.KLSAC.observe` -- the same call in-process
training makes per environment step, so warm-up (line 1), the ALD dictionary build
(line 2, Algorithm 1), the LS²BR critic solve (Eq. (19), line 13) and the delayed actor
update (Eq. (22), line 14) happen exactly as in ``klsac_core.training.train``. Subscription
callbacks only append to the queue, so ingestion never waits for a solve.

In ``async`` mode a backlog above ``max_backlog`` makes the thread store transitions
without an update until it has caught up (the update-to-data ratio drops rather than the
published policy going stale); ``max_backlog: null`` keeps one update per transition.
In ``lockstep`` mode weights and progress are published after every transition.

Weights are published (through a callback) whenever ``agent.actor_updates`` -- the policy
version -- changes; checkpoints are written between rounds every ``checkpoint_interval``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from klsac_core.agent import KLSAC, UpdateStats

from .config import TrainerConfig
from .conversions import WEIGHTS_FORMAT, ProgressInfo, TransitionRecord, WeightsInfo
from .ingest import EpisodeResult, EpisodeTracker, IngestQueue
from .resume import save_generation

__all__ = ["LoopCallbacks", "TrainerLoop", "new_run_state", "store_without_update"]

Logger = Callable[[str, str], None]


def _no_log(level: str, text: str) -> None:
    return None


@dataclass
class LoopCallbacks:
    """What the loop calls (from the trainer thread).

    Attributes:
        publish_weights: a new policy version (also called once at start).
        publish_progress: progress after a round (lock-step: after every transition).
        on_episode: an episode finished.
        log: ``(level, text)`` with level ``debug|info|warn|error``.
    """

    publish_weights: Callable[[WeightsInfo], None] = lambda info: None
    publish_progress: Callable[[ProgressInfo], None] = lambda info: None
    on_episode: Callable[[EpisodeResult], None] = lambda res: None
    log: Logger = _no_log


def new_run_state() -> dict[str, Any]:
    """Trainer state of a fresh run (what ``trainer.json`` holds)."""
    return {
        "run_id": uuid.uuid4().hex[:12],
        "created_wall_time": time.time(),
        "restarts": 0,
        "worker_next_seq": {},
        "worker_session": {},
        "episodes": {"episodes": 0, "history": []},
        "updates_skipped": 0,
        "update_errors": 0,
        "checkpoints": 0,
    }


def store_without_update(agent: KLSAC, rec: TransitionRecord) -> None:
    """Store a transition the way ``KLSAC.observe`` does, but run no update.

    Only used when the trainer is behind (``max_backlog``) or past ``max_transitions``.
    The next ``observe`` call catches up on what the schedule depends on: it builds the
    dictionary if due and grows it over every transition stored since the last pass.
    """
    agent.buffer.add(rec.obs, rec.action, rec.reward, rec.next_obs, rec.terminated, rec.truncated)
    agent.env_steps += 1
    if rec.terminated or rec.truncated:
        agent.episodes += 1


class _Timing:
    """Recent durations [s] of one kind of work."""

    def __init__(self, n: int = 500) -> None:
        self.values: deque[float] = deque(maxlen=n)
        self.count = 0
        self.total = 0.0

    def add(self, seconds: float) -> None:
        self.values.append(seconds)
        self.count += 1
        self.total += seconds

    def summary(self) -> dict[str, float]:
        if not self.values:
            return {"n": 0, "mean_ms": math.nan, "p50_ms": math.nan, "p95_ms": math.nan}
        v = np.asarray(self.values) * 1e3
        return {
            "n": self.count,
            "mean_ms": float(v.mean()),
            "p50_ms": float(np.percentile(v, 50)),
            "p95_ms": float(np.percentile(v, 95)),
        }


class TrainerLoop:
    """Runs Algorithm 2 on the trainer thread (see the module docstring).

    Args:
        agent: the learner (fresh or restored).
        cfg: the schedule.
        queue: ingestion queue filled by the subscription callbacks.
        callbacks: publishing and logging hooks.
        run_state: trainer state (``new_run_state()`` or the one of a checkpoint).
        checkpoint_dir: where generations go (None: no checkpoints).
        clock: monotonic clock [s].
        episode_metrics: task metrics of an episode's final transition (diagnostics).
    """

    def __init__(
        self,
        agent: KLSAC,
        cfg: TrainerConfig,
        queue: IngestQueue,
        callbacks: LoopCallbacks | None = None,
        run_state: Mapping[str, Any] | None = None,
        checkpoint_dir: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        episode_metrics: Callable[[TransitionRecord], Mapping[str, float]] | None = None,
    ) -> None:
        self.agent = agent
        self.cfg = cfg
        self.queue = queue
        self.cb = callbacks or LoopCallbacks()
        state = dict(run_state or new_run_state())
        self.run_id = str(state["run_id"])
        self._state = state
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else None
        self.signing_key: bytes | None = None  # trainer_node signing_key_file: sign every generation
        self._clock = clock
        self.worker_next_seq: dict[str, int] = {k: int(v) for k, v in state.get("worker_next_seq", {}).items()}
        self.worker_session: dict[str, int] = {k: int(v) for k, v in state.get("worker_session", {}).items()}
        self.episodes = EpisodeTracker.from_state(
            state.get("episodes", {}), window=cfg.stats_window, metrics=episode_metrics
        )
        self.updates_skipped = int(state.get("updates_skipped", 0))
        self.update_errors = int(state.get("update_errors", 0))
        self.checkpoints = int(state.get("checkpoints", 0))
        self.critic_time = _Timing()
        self.actor_time = _Timing()
        # critic-only updates that solved Eq. (19) (every one in batch mode, every
        # buffer_solve_interval-th in buffer mode)
        self.solve_time = _Timing()
        self.update_time = _Timing()
        self.dictionary_build_s = math.nan
        self.checkpoint_time = _Timing(50)
        self.last: UpdateStats | None = None
        self._published_version = -1
        self._published_uniform = False
        self._last_weights_t = -math.inf
        self._last_progress_t = -math.inf
        self._last_ckpt_t = clock()
        self._last_ckpt_path: Path | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ckpt_requested = threading.Event()
        self._thread: threading.Thread | None = None
        self._snapshot: dict[str, Any] = {}
        self._refresh_snapshot()

    # ------------------------------------------------------------------ thread control
    def start(self) -> None:
        """Publish the current weights and start the trainer thread."""
        self.publish_weights(force=True)
        self._publish_progress(force=True)
        self._thread = threading.Thread(target=self.run, name="klsac-trainer", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 30.0, checkpoint: bool = True) -> None:
        """Stop the thread after the current update, process what is queued, publish the
        final weights and progress, and write a final checkpoint."""
        self._stop.set()
        self.queue.notify()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                self._log("error", f"trainer thread still busy after {timeout:.0f} s: no final checkpoint")
                return
        self.process(self.queue.drain())
        self.publish_weights()
        self._publish_progress(force=True)
        if checkpoint and self.checkpoint_dir is not None:
            self.checkpoint()
        self._refresh_snapshot()

    def request_checkpoint(self) -> None:
        """Ask the trainer thread to write a checkpoint after the current round (any thread)."""
        self._ckpt_requested.set()
        self.queue.notify()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def run(self) -> None:
        """Thread body: drain, process, publish, checkpoint, until ``stop``."""
        while not self._stop.is_set():
            if self.queue.wait(0.05):
                self.process(self.queue.drain(self.cfg.drain_batch))
            now = self._clock()
            self._publish_progress()
            if (self._published_version != self.agent.actor_updates
                    or self._published_uniform != self._explore_uniform):
                self.publish_weights()  # a rate-limited version still pending
            if self.checkpoint_dir is not None and (
                self._ckpt_requested.is_set()
                or (self.cfg.checkpoint_interval > 0 and now - self._last_ckpt_t >= self.cfg.checkpoint_interval)
            ):
                self._ckpt_requested.clear()
                self.checkpoint()
            self._refresh_snapshot()

    # ------------------------------------------------------------------ processing
    @property
    def budget_left(self) -> bool:
        return self.cfg.max_transitions is None or self.agent.env_steps < self.cfg.max_transitions

    @property
    def phase(self) -> str:
        if not self.budget_left:
            return "done"
        return "training" if self.agent.warmed_up else "warmup"

    def process(self, records: Iterable[TransitionRecord]) -> int:
        """Store ``records`` (in order) and run the updates Algorithm 2 schedules.

        Returns:
            Number of records processed.
        """
        recs = list(records)
        lockstep = self.cfg.mode == "lockstep"
        for i, rec in enumerate(recs):
            backlog = len(self.queue) + len(recs) - i - 1
            update = self.budget_left and (
                lockstep
                or self.cfg.max_backlog is None
                or not self.agent.warmed_up
                or backlog <= self.cfg.max_backlog
            )
            self._process_one(rec, update)
            if lockstep:
                self.publish_weights()
                self._publish_progress(force=True)
        if recs and not lockstep:
            self.publish_weights()
        return len(recs)

    def _process_one(self, rec: TransitionRecord, update: bool) -> None:
        agent = self.agent
        if update:
            was_warm = agent.warmed_up
            try:
                st = agent.observe(rec.obs, rec.action, rec.reward, rec.next_obs, rec.terminated, rec.truncated)
            except Exception as err:  # noqa: BLE001 - one bad solve must not end training
                self.update_errors += 1
                self._log("error", f"update failed at transition {agent.env_steps}: {err!r}")
                st = None
            if st is not None:
                self.last = st
                self.update_time.add(st.seconds)
                if not was_warm and agent.warmed_up:
                    self.dictionary_build_s = st.seconds
                    self._log(
                        "info",
                        f"warm-up done after {agent.env_steps} transitions: dictionary of "
                        f"{len(agent.dictionary)} atoms built (Algorithm 1), first LS2BR solve "
                        f"residual {st.critic_residual:.4g}, {st.seconds:.2f} s",
                    )
                elif st.actor_updated:
                    self.actor_time.add(st.seconds)
                else:
                    self.critic_time.add(st.seconds)
                    if st.critic_solved:
                        self.solve_time.add(st.seconds)
        else:
            store_without_update(agent, rec)
            if agent.warmed_up:
                self.updates_skipped += 1
        self.worker_next_seq[rec.worker_id] = rec.seq + 1
        if rec.session:
            self.worker_session[rec.worker_id] = rec.session
        res = self.episodes.add(rec)
        if res is not None:
            self.cb.on_episode(res)

    # ------------------------------------------------------------------ publishing
    def weights_info(self) -> WeightsInfo:
        """The current policy as a weights message payload."""
        agent = self.agent
        return WeightsInfo(
            run_id=self.run_id,
            version=int(agent.actor_updates),
            format=WEIGHTS_FORMAT,
            data=agent.policy().state_bytes(),
            transitions=int(agent.env_steps),
            critic_updates=int(agent.critic_updates),
            actor_updates=int(agent.actor_updates),
            explore_uniform=self._explore_uniform,
        )

    @property
    def _explore_uniform(self) -> bool:
        """Warm-up with ``agent.warmup_policy: uniform`` (what ``KLSAC.predict`` does in process)."""
        return not self.agent.warmed_up and self.agent.config.agent.warmup_policy == "uniform"

    def publish_weights(self, force: bool = False) -> bool:
        """Publish the weights if their version (or the uniform warm-up flag) changed
        (rate limit ``weights_min_interval``)."""
        version = self.agent.actor_updates
        if not force and version == self._published_version and self._explore_uniform == self._published_uniform:
            return False
        now = self._clock()
        if not force and now - self._last_weights_t < self.cfg.weights_min_interval:
            return False
        self.cb.publish_weights(self.weights_info())
        self._published_version = version
        self._published_uniform = self._explore_uniform
        self._last_weights_t = now
        return True

    def progress_info(self) -> ProgressInfo:
        a = self.agent
        return ProgressInfo(
            run_id=self.run_id,
            phase=self.phase,
            transitions=int(a.env_steps),
            version=int(self._published_version if self._published_version >= 0 else a.actor_updates),
            critic_updates=int(a.critic_updates),
            actor_updates=int(a.actor_updates),
            worker_next_seq=dict(self.worker_next_seq),
            explore_uniform=self._published_uniform,
        )

    def _publish_progress(self, force: bool = False) -> None:
        now = self._clock()
        if force or now - self._last_progress_t >= self.cfg.progress_period:
            self.cb.publish_progress(self.progress_info())
            self._last_progress_t = now

    # ------------------------------------------------------------------ checkpoints
    def trainer_state(self) -> dict[str, Any]:
        """JSON-able state saved next to the agent."""
        state = dict(self._state)
        state.update(
            {
                "run_id": self.run_id,
                "worker_next_seq": dict(self.worker_next_seq),
                "worker_session": dict(self.worker_session),
                "episodes": self.episodes.state(),
                "updates_skipped": self.updates_skipped,
                "update_errors": self.update_errors,
                "checkpoints": self.checkpoints + 1,
                "transitions": int(self.agent.env_steps),
                "version": int(self.agent.actor_updates),
                "checkpoint_interval": self.cfg.checkpoint_interval,
            }
        )
        return state

    def _log(self, level: str, text: str) -> None:
        """``callbacks.log``, whose failure is never the training thread's end."""
        try:
            self.cb.log(level, text)
        except Exception as err:  # noqa: BLE001 - a logger must not stop training
            print(f"trainer log failed ({err!r}): [{level}] {text}", file=sys.stderr, flush=True)

    def checkpoint(self) -> Path | None:
        """Write a generation now (trainer thread, or after ``stop``); a failure is logged
        and the next interval tries again."""
        if self.checkpoint_dir is None:
            return None
        t0 = time.perf_counter()
        try:
            path = save_generation(self.checkpoint_dir, self.agent, self.trainer_state(), self.cfg.checkpoint_keep,
                                   signing_key=self.signing_key)
        except Exception as err:  # noqa: BLE001 - a full disk must not end training
            self._log("error", f"checkpoint failed: {err!r}")
            self._last_ckpt_t = self._clock()
            return None
        dt = time.perf_counter() - t0
        self.checkpoints += 1
        self.checkpoint_time.add(dt)
        self._last_ckpt_t = self._clock()
        self._last_ckpt_path = path
        self._log(
            "info",
            f"checkpoint {path.name}: {self.agent.env_steps} transitions, {self.episodes.episodes} episodes, "
            f"policy v{self.agent.actor_updates}, {dt * 1e3:.0f} ms",
        )
        self._refresh_snapshot()
        return path

    # ------------------------------------------------------------------ statistics
    def _refresh_snapshot(self) -> None:
        a = self.agent
        last = self.last
        summary = self.episodes.summary()
        crit = self.critic_time.summary()
        act = self.actor_time.summary()
        solve = self.solve_time.summary()
        snap: dict[str, Any] = {
            "run_id": self.run_id,
            "phase": self.phase,
            "transitions": int(a.env_steps),
            "buffer_size": len(a.buffer),
            "episodes": self.episodes.episodes,
            "dictionary_size": len(a.dictionary),
            "critic_updates": int(a.critic_updates),
            "actor_updates": int(a.actor_updates),
            "policy_version": int(a.actor_updates),
            "published_version": int(self._published_version),
            "critic_residual": last.critic_residual if last else math.nan,
            "critic_method": last.critic_method if last else "none",
            "q_mean": last.q_mean if last else math.nan,
            "critic_weights_finite": bool(all(np.all(np.isfinite(w)) for w in a.w)),
            "alpha": a.alpha,
            "actor_loss": last.actor_loss if last and last.actor_updated else math.nan,
            "return_mean": summary["return_mean"],
            "success_rate": summary["success_rate"],
            "episode_length_mean": summary["length_mean"],
            **{k: v for k, v in summary.items() if k not in ("return_mean", "success_rate", "length_mean")},
            "last_return": self.episodes.history[-1].episode_return if self.episodes.history else math.nan,
            "backlog": len(self.queue),
            "updates_skipped": self.updates_skipped,
            "update_errors": self.update_errors,
            "critic_update_ms_mean": crit["mean_ms"],
            "critic_update_ms_p50": crit["p50_ms"],
            "actor_update_ms_mean": act["mean_ms"],
            "actor_update_ms_p50": act["p50_ms"],
            "critic_solve_ms_mean": solve["mean_ms"],
            "critic_solve_ms_p50": solve["p50_ms"],
            "critic_solves": solve["n"],
            "dictionary_build_s": self.dictionary_build_s,
            "checkpoints": self.checkpoints,
            "last_checkpoint": self._last_ckpt_path.name if self._last_ckpt_path else "",
            "checkpoint_age_s": self._clock() - self._last_ckpt_t,
        }
        with self._lock:
            self._snapshot = snap

    def snapshot(self) -> dict[str, Any]:
        """Latest statistics (thread-safe copy; refreshed every round)."""
        with self._lock:
            return dict(self._snapshot)
