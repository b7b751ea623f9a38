"""The acting side of training over topics (pure, no ROS): used by ``policy_node`` in
training mode, by the in-process reference run and by the tests' acting loops.

* :class:`PolicyHolder` -- the acting policy; new weights are *offered* whenever they
  arrive (deserialised right away) and *swapped in* only at a control-step boundary, in
  place, so the sampler's random stream continues and no step is skipped;
* :class:`TransitionAssembler` -- pairs the decision at step ``t`` (``s_t``, ``a_t``) with
  the outcome the simulator reports for it (``r_t``, ``s_t+1``, end flags) into a
  :class:`~klsac_ros.training.conversions.TransitionRecord` with the worker's ``seq``;
* :class:`LockstepGate` -- lock-step training: may the next control step start, i.e. has
  the trainer processed every transition sent and is its newest policy in use;
* :class:`EpisodeSequencer` -- which simulator episode the worker trains in and when it
  asks for a reset: exactly one reset per training episode, whatever copies of old states
  (the simulator's idle re-sends, late deliveries) arrive around the reset;
* :func:`reset_seed` -- the seed of each episode's reset, as ``klsac_core.training.train``
  does it (the first reset is seeded, later ones continue the env's own stream).
"""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from klsac_core.policy import ActorPolicy

from .conversions import WEIGHTS_FORMAT, ProgressInfo, TransitionRecord, WeightsInfo

__all__ = ["EpisodeSequencer", "LockstepGate", "PolicyHolder", "SamplingPolicy", "StateVerdict",
           "TransitionAssembler", "reset_seed"]


def reset_seed(episode_index: int, first_seed: int) -> int:
    """Seed for the reset of episode ``episode_index`` (0-based): ``first_seed`` for the
    first, ``-1`` ("continue the env's random stream", ``ResetEpisode`` semantics) after."""
    return int(first_seed) if episode_index == 0 else -1


@dataclass(frozen=True)
class StateVerdict:
    """What to do with one simulator state: ``"act"``, ``"skip"`` or ``"reset"`` (call the
    reset service with ``seed`` now, then report :meth:`EpisodeSequencer.reset_done`)."""

    action: str
    seed: int | None = None


class EpisodeSequencer:
    """Episodes of one training worker over the simulator's reset service (thread-safe).

    The simulator numbers its episodes (``TaskStatus.episode``, increasing with every
    reset). The worker trains in one at a time: it asks for a reset when the state it sees
    is not the running training episode's, or ends it; a state of the episode the reset
    was asked from (or older) seen after the request -- the lock-step simulator re-sends
    its current state when idle, and a copy may be delivered after the reset's response --
    is skipped, never a second reset: every extra ``reset(-1)`` would move the env's
    layout stream on and the run would no longer equal the in-process one
    (:func:`klsac_core.training.train`: ``reset(first_seed)``, then ``reset(-1)`` once per
    episode). A training episode starts with step 0 of a newer simulator episode. A
    refused or failed reset is asked again at the next state.

    Args:
        first_seed: seed of the first training episode's reset (:func:`reset_seed`).
        max_episodes: training episodes to start (0: unlimited); then every state is skipped.
    """

    def __init__(self, first_seed: int, max_episodes: int = 0) -> None:
        self.first_seed = int(first_seed)
        self.max_episodes = int(max_episodes)
        self.episode: int | None = None  # simulator episode id of the running training episode
        self.started = 0
        self.finished = False
        self.resets_asked = 0
        self._reset_from: int | None = None  # simulator episode id when the pending reset was asked
        self._in_flight = False
        self._lock = threading.Lock()

    def on_state(self, episode: int, step: int, ended: bool) -> StateVerdict:
        """A state of simulator episode ``episode`` at ``step`` (``ended``: terminated or
        truncated) arrived: act on it, skip it, or ask for a reset."""
        with self._lock:
            if self.finished:
                return StateVerdict("skip")
            if self._reset_from is None and episode == self.episode:
                return self._ask(episode) if ended else StateVerdict("act")
            if self._reset_from is not None:
                if episode <= self._reset_from:
                    return StateVerdict("skip")  # a copy of a state from before the reset asked for
                if step == 0 and not ended:
                    self.episode, self._reset_from = episode, None  # the reset we asked for happened
                    self.started += 1
                    return StateVerdict("act")
            return self._ask(episode)

    def _ask(self, episode: int) -> StateVerdict:
        if self._in_flight:
            return StateVerdict("skip")
        if self.max_episodes and self.started >= self.max_episodes:
            self.finished = True
            return StateVerdict("skip")
        self._in_flight = True
        self._reset_from = episode
        self.resets_asked += 1
        return StateVerdict("reset", reset_seed(self.started, self.first_seed))

    def reset_done(self, success: bool) -> None:
        """The reset service answered (``success`` False: refused, failed or no answer)."""
        with self._lock:
            self._in_flight = False
            if not success and self._reset_from is not None:
                self._reset_from = None  # ask again at the next state


class PolicyHolder:
    """Current acting policy with hot-swap between control steps (thread-safe ``offer``).

    While the weights say ``explore_uniform`` (warm-up with ``agent.warmup_policy:
    uniform``) stochastic predictions are uniform in ``[-1, 1]`` from the holder's own
    seeded numpy generator, as ``KLSAC.predict`` does in process.

    Args:
        seed: seed of the action sampler (kept across swaps).
        policy: initial policy (None: wait for the first weights).
    """

    def __init__(self, seed: int = 0, policy: ActorPolicy | None = None) -> None:
        self.seed = int(seed)
        self.policy: ActorPolicy | None = policy
        self.run_id = ""
        self.explore_uniform = False
        self._uniform_rng = np.random.default_rng(int(seed))
        self._pending: tuple[WeightsInfo, ActorPolicy] | None = None
        self._lock = threading.Lock()
        self.swaps = 0
        self.rejected = 0

    @property
    def obs_dim(self) -> int | None:
        """Observation size of the policy in use (None: none yet)."""
        return None if self.policy is None else int(self.policy.obs_dim)

    @property
    def version(self) -> int:
        """Version in use (-1: no policy yet)."""
        return -1 if self.policy is None else int(self.policy.version)

    @property
    def pending_version(self) -> int | None:
        with self._lock:
            return None if self._pending is None else self._pending[0].version

    def offer(self, info: WeightsInfo) -> None:
        """New weights arrived: deserialise now, swap at the next :meth:`swap`.

        Raises:
            ValueError: unknown format or bytes that are not a KLSAC policy (nothing changes).
        """
        if info.format != WEIGHTS_FORMAT:
            self.rejected += 1
            raise ValueError(f"weights format {info.format!r}, expected {WEIGHTS_FORMAT!r}")
        try:
            new = ActorPolicy.from_state_bytes(info.data, seed=self.seed)
        except ValueError:
            self.rejected += 1
            raise
        with self._lock:
            self._pending = (info, new)

    def swap(self) -> bool:
        """Adopt the newest offered weights (call between control steps); True if swapped.

        Weights are copied into the current actor in place when the architecture and the
        observation bounds match, so the sampler's generator keeps its stream.
        """
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return False
        info, new = pending
        cur = self.policy
        same = (
            cur is not None
            and cur.actor.config_dict() == new.actor.config_dict()
            and np.array_equal(cur.normalizer.low, new.normalizer.low)
            and np.array_equal(cur.normalizer.high, new.normalizer.high)
        )
        if same and cur is not None:
            cur.actor.load_state_dict(new.actor.state_dict())
            cur.version = new.version
        else:
            self.policy = new
        self.run_id = info.run_id
        self.explore_uniform = bool(info.explore_uniform)
        self.swaps += 1
        return True

    def predict(self, obs: ArrayLike, deterministic: bool = False) -> np.ndarray:
        """Action in ``[-1, 1]`` from the policy in use.

        Raises:
            RuntimeError: no weights received yet.
        """
        if self.policy is None:
            raise RuntimeError("no policy weights received yet")
        if self.explore_uniform and not deterministic:
            return self._uniform_rng.uniform(-1.0, 1.0, size=self.policy.act_dim)
        return self.policy.predict(np.asarray(obs), deterministic=deterministic)


class SamplingPolicy:
    """``predict`` that always samples from ``holder`` (training explores whatever the
    caller asks for; ``policy_node`` passes its ``deterministic`` parameter)."""

    def __init__(self, holder: PolicyHolder) -> None:
        self.holder = holder

    @property
    def obs_dim(self) -> int | None:
        return self.holder.obs_dim

    def predict(self, obs: ArrayLike, deterministic: bool = False) -> np.ndarray:
        return self.holder.predict(obs, deterministic=False)


@dataclass
class _Decision:
    obs: np.ndarray
    action: np.ndarray
    version: int
    episode: int
    step: int
    seed: int


class TransitionAssembler:
    """Builds the worker's transitions, numbering them ``seq = 0, 1, 2, ...``.

    Args:
        worker_id: the worker's id.
        first_seq: the first ``seq``.
        session: this worker process's id in every transition (default: 63 random bits
            from the OS, drawn once; it names the process, it takes no part in learning).
    """

    def __init__(self, worker_id: str, first_seq: int = 0, session: int | None = None) -> None:
        self.worker_id = worker_id
        self.next_seq = int(first_seq)
        self.session = int(session) if session is not None else secrets.randbits(63) | 1
        self._decision: _Decision | None = None

    @property
    def pending(self) -> bool:
        """A decision waits for its outcome."""
        return self._decision is not None

    @property
    def pending_step(self) -> int | None:
        return None if self._decision is None else self._decision.step

    def decide(self, obs: ArrayLike, action: ArrayLike, version: int, episode: int, step: int, seed: int) -> None:
        """Remember the decision taken at ``step`` (replaces an unanswered one)."""
        self._decision = _Decision(
            np.array(obs, dtype=np.float64), np.array(action, dtype=np.float64), int(version), int(episode),
            int(step), int(seed),
        )

    def discard(self) -> None:
        """Forget an unanswered decision (the episode was reset under it)."""
        self._decision = None

    def outcome(
        self,
        next_obs: ArrayLike,
        reward: float,
        terminated: bool,
        truncated: bool,
        success: bool,
        stamp_ns: int = 0,
    ) -> TransitionRecord:
        """Close the pending decision with what the step produced.

        Raises:
            RuntimeError: no pending decision.
        """
        d = self._decision
        if d is None:
            raise RuntimeError("outcome() without a pending decision")
        self._decision = None
        rec = TransitionRecord(
            worker_id=self.worker_id,
            seq=self.next_seq,
            policy_version=d.version,
            episode=d.episode,
            step=d.step,
            episode_seed=d.seed,
            obs=d.obs,
            action=d.action,
            reward=float(reward),
            next_obs=np.array(next_obs, dtype=np.float64),
            terminated=bool(terminated),
            truncated=bool(truncated),
            success=bool(success),
            stamp_ns=int(stamp_ns),
            session=self.session,
        )
        self.next_seq += 1
        return rec


class LockstepGate:
    """Lock-step training: the next control step waits for the trainer.

    Ready when the latest ``TrainerProgress`` lists every transition this worker sent as
    processed and the policy in use is at least the version that progress names (the
    weights and the progress travel on different topics, in either order).
    """

    def __init__(self, worker_id: str) -> None:
        self.worker_id = worker_id
        self._progress: ProgressInfo | None = None
        self._lock = threading.Lock()

    def update(self, info: ProgressInfo) -> None:
        with self._lock:
            self._progress = info

    @property
    def progress(self) -> ProgressInfo | None:
        with self._lock:
            return self._progress

    def processed(self) -> int:
        """Transitions of this worker the trainer has processed (per its latest progress)."""
        p = self.progress
        return 0 if p is None else int(p.worker_next_seq.get(self.worker_id, 0))

    def ready(self, sent: int, holder: PolicyHolder) -> bool:
        """May the next step start, after ``sent`` transitions and with ``holder``'s policy?

        ``holder.swap()`` is expected right before this check (a pending version counts).
        """
        if sent == 0:
            return holder.policy is not None
        p = self.progress
        if p is None or self.processed() < sent:
            return False
        return holder.version > p.version or (
            holder.version == p.version and holder.explore_uniform == p.explore_uniform
        )
