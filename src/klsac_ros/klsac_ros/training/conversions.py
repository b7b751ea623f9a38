"""``klsac_interfaces`` training messages <-> numpy / plain Python (pure, no running graph).

Message classes are passed in (``msg_type``) where a message is built, so this module can
be imported and most of it tested without the generated interfaces. Float arrays go in as
``array.array('d')`` and come out through ``numpy.frombuffer`` (both ~100x faster than
element-wise conversion, see ``platform.md``); the weights blob goes in as ``bytes``.
"""

from __future__ import annotations

import array
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ur5_sim_bridge.conversions import diagnostics_msg

__all__ = [
    "WEIGHTS_FORMAT",
    "CdrError",
    "ProgressInfo",
    "TransitionRecord",
    "WeightsInfo",
    "diagnostics_msg",
    "progress_from_msg",
    "progress_msg",
    "record_from_cdr",
    "record_from_msg",
    "transition_msg",
    "weights_from_msg",
    "weights_msg",
]

#: ``PolicyWeights.format`` of a ``klsac_core.policy.ActorPolicy.state_bytes()`` blob.
WEIGHTS_FORMAT = "klsac_core.ActorPolicy.state_bytes"


def _f64(values: ArrayLike) -> array.array:
    arr = np.ascontiguousarray(values, dtype=np.float64).ravel()
    return array.array("d", arr.tobytes())


def _from_f64(field: Any) -> NDArray[np.float64]:
    """A ``float64[]`` field (``array.array('d')``, list or ndarray) as a float64 copy."""
    if isinstance(field, array.array) and field.typecode == "d":
        return np.frombuffer(field, dtype=np.float64).copy()
    return np.array(field, dtype=np.float64).ravel()


@dataclass(slots=True)
class TransitionRecord:
    """One transition as the trainer sees it (the content of a ``Transition`` message).

    Attributes:
        worker_id: acting worker's id (``"w0"``).
        seq: per-worker transition counter (0, 1, 2, ...).
        policy_version: actor weights version that chose the action.
        episode: per-worker episode counter (first = 1).
        step: control step in the episode (0-based; ``obs`` was observed at this step).
        episode_seed: seed of the episode's reset (-1: unseeded).
        obs / action / next_obs: float64 vectors.
        reward: the task reward of the step.
        terminated / truncated: the end flags (only ``terminated`` stops the bootstrap).
        success: the task's success test after the step.
        stamp_ns: header stamp [ns] (sim time of ``next_obs`` in lock-step).
        session: the worker process's random id (0: unknown, e.g. an old bag); a new one
            means the worker restarted its ``seq`` counter.
    """

    worker_id: str
    seq: int
    policy_version: int
    episode: int
    step: int
    episode_seed: int
    obs: NDArray[np.float64]
    action: NDArray[np.float64]
    reward: float
    next_obs: NDArray[np.float64]
    terminated: bool
    truncated: bool
    success: bool = False
    stamp_ns: int = 0
    session: int = 0

    @property
    def done(self) -> bool:
        """The episode ended with this transition."""
        return self.terminated or self.truncated


def transition_msg(msg_type: Any, rec: TransitionRecord, stamp: Any | None = None) -> Any:
    """Fill a ``klsac_interfaces/Transition`` from a record (``stamp``: header stamp)."""
    msg = msg_type()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = "base_link"
    msg.worker_id = rec.worker_id
    msg.seq = int(rec.seq)
    msg.policy_version = int(rec.policy_version)
    msg.episode = int(rec.episode)
    msg.step = int(rec.step)
    msg.episode_seed = int(rec.episode_seed)
    msg.observation = _f64(rec.obs)
    msg.action = _f64(rec.action)
    msg.reward = float(rec.reward)
    msg.next_observation = _f64(rec.next_obs)
    msg.terminated = bool(rec.terminated)
    msg.truncated = bool(rec.truncated)
    msg.success = bool(rec.success)
    msg.session = int(rec.session)
    return msg


def record_from_msg(msg: Any) -> TransitionRecord:
    """Read a ``Transition`` message into a record (no validation; see ``ingest``)."""
    stamp = msg.header.stamp
    return TransitionRecord(
        worker_id=str(msg.worker_id),
        seq=int(msg.seq),
        policy_version=int(msg.policy_version),
        episode=int(msg.episode),
        step=int(msg.step),
        episode_seed=int(msg.episode_seed),
        obs=_from_f64(msg.observation),
        action=_from_f64(msg.action),
        reward=float(msg.reward),
        next_obs=_from_f64(msg.next_observation),
        terminated=bool(msg.terminated),
        truncated=bool(msg.truncated),
        success=bool(msg.success),
        stamp_ns=int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
        session=int(getattr(msg, "session", 0)),
    )


class CdrError(ValueError):
    """Serialized bytes that are not a well-formed ``Transition``."""


_U32 = struct.Struct("<I")
_HEAD = struct.Struct("<iII")  # stamp.sec, stamp.nanosec, len(frame_id)
_IDS = struct.Struct("<QIII")  # seq, policy_version, episode, step
_SEED = struct.Struct("<qI")  # episode_seed, len(observation)
_U64 = struct.Struct("<Q")  # session
_F64 = struct.Struct("<d")


def _f64_array(buf: bytes, body: int, count: int) -> tuple[NDArray[np.float64], int]:
    """``count`` doubles at body offset ``body`` (8-aligned when non-empty); returns the
    array (a copy) and the offset after it."""
    if count:
        body = (body + 7) & ~7
    arr = np.frombuffer(buf, dtype="<f8", count=count, offset=4 + body).copy()
    return arr, body + 8 * count


def record_from_cdr(data: bytes) -> TransitionRecord:
    """Parse a serialized ``klsac_interfaces/Transition`` (a ``raw=True`` subscription's
    bytes) straight into a record: about 4x cheaper than rclpy's deserialisation into a
    Python message followed by :func:`record_from_msg`, which the trainer's ingestion rate
    needs (see ``benchmarks/results/trainer.md``).

    The layout is the field order of ``Transition.msg`` in little-endian XCDR1 (alignment
    counted from the end of the 4-byte encapsulation header); the tests check it against
    ``rclpy.serialization.serialize_message`` for many field values.

    Raises:
        CdrError: not little-endian CDR, truncated, or inconsistent lengths.
    """
    b = data if isinstance(data, bytes) else bytes(data)
    if len(b) < 16 or b[0] != 0 or b[1] != 1:
        raise CdrError("not a little-endian CDR Transition")
    size = len(b) - 4
    try:
        sec, nanosec, flen = _HEAD.unpack_from(b, 4)
        off = (12 + flen + 3) & ~3
        (wlen,) = _U32.unpack_from(b, 4 + off)
        if wlen == 0 or off + 4 + wlen > size:
            raise CdrError("bad worker_id length")
        worker = b[8 + off : 8 + off + wlen - 1].decode("utf-8", errors="replace")
        off = (off + 4 + wlen + 7) & ~7
        seq, version, episode, step = _IDS.unpack_from(b, 4 + off)
        off = (off + 20 + 7) & ~7
        seed, n_obs = _SEED.unpack_from(b, 4 + off)
        obs, off = _f64_array(b, off + 12, n_obs)
        off = (off + 3) & ~3
        (n_act,) = _U32.unpack_from(b, 4 + off)
        action, off = _f64_array(b, off + 4, n_act)
        off = (off + 7) & ~7
        (reward,) = _F64.unpack_from(b, 4 + off)
        off += 8
        (n_next,) = _U32.unpack_from(b, 4 + off)
        next_obs, off = _f64_array(b, off + 4, n_next)
        if off + 3 > size:
            raise CdrError("truncated before the end flags")
        terminated, truncated, success = b[4 + off] != 0, b[5 + off] != 0, b[6 + off] != 0
        off = (off + 3 + 7) & ~7
        (session,) = _U64.unpack_from(b, 4 + off)
    except (struct.error, ValueError) as err:
        if isinstance(err, CdrError):
            raise
        raise CdrError(f"truncated or inconsistent Transition bytes ({err})") from err
    return TransitionRecord(
        worker_id=worker,
        seq=int(seq),
        policy_version=int(version),
        episode=int(episode),
        step=int(step),
        episode_seed=int(seed),
        obs=obs,
        action=action,
        reward=float(reward),
        next_obs=next_obs,
        terminated=terminated,
        truncated=truncated,
        success=success,
        stamp_ns=int(sec) * 1_000_000_000 + int(nanosec),
        session=int(session),
    )


@dataclass(frozen=True)
class WeightsInfo:
    """Content of a ``PolicyWeights`` message."""

    run_id: str
    version: int
    format: str
    data: bytes
    transitions: int
    critic_updates: int
    actor_updates: int
    explore_uniform: bool = False


def weights_msg(msg_type: Any, info: WeightsInfo, stamp: Any | None = None) -> Any:
    """Fill a ``klsac_interfaces/PolicyWeights``."""
    msg = msg_type()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.run_id = info.run_id
    msg.version = int(info.version)
    msg.format = info.format
    msg.data = bytes(info.data)
    msg.transitions = int(info.transitions)
    msg.critic_updates = int(info.critic_updates)
    msg.actor_updates = int(info.actor_updates)
    msg.explore_uniform = bool(info.explore_uniform)
    return msg


def weights_from_msg(msg: Any) -> WeightsInfo:
    """Read a ``PolicyWeights`` message."""
    data = msg.data
    blob = data.tobytes() if isinstance(data, array.array) else bytes(data)
    return WeightsInfo(
        run_id=str(msg.run_id),
        version=int(msg.version),
        format=str(msg.format),
        data=blob,
        transitions=int(msg.transitions),
        critic_updates=int(msg.critic_updates),
        actor_updates=int(msg.actor_updates),
        explore_uniform=bool(msg.explore_uniform),
    )


@dataclass(frozen=True)
class ProgressInfo:
    """Content of a ``TrainerProgress`` message."""

    run_id: str
    phase: str
    transitions: int
    version: int
    critic_updates: int
    actor_updates: int
    worker_next_seq: Mapping[str, int]
    explore_uniform: bool = False


def progress_msg(msg_type: Any, info: ProgressInfo, stamp: Any | None = None) -> Any:
    """Fill a ``klsac_interfaces/TrainerProgress``."""
    msg = msg_type()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.run_id = info.run_id
    msg.phase = info.phase
    msg.transitions = int(info.transitions)
    msg.version = int(info.version)
    msg.critic_updates = int(info.critic_updates)
    msg.actor_updates = int(info.actor_updates)
    msg.worker_ids = [str(k) for k in info.worker_next_seq]
    msg.worker_next_seq = [int(v) for v in info.worker_next_seq.values()]
    msg.explore_uniform = bool(info.explore_uniform)
    return msg


def progress_from_msg(msg: Any) -> ProgressInfo:
    """Read a ``TrainerProgress`` message."""
    return ProgressInfo(
        run_id=str(msg.run_id),
        phase=str(msg.phase),
        transitions=int(msg.transitions),
        version=int(msg.version),
        critic_updates=int(msg.critic_updates),
        actor_updates=int(msg.actor_updates),
        worker_next_seq=dict(zip((str(w) for w in msg.worker_ids), (int(s) for s in msg.worker_next_seq))),
        explore_uniform=bool(msg.explore_uniform),
    )


# diagnostics_msg: one home, ur5_sim_bridge.conversions (sim_node publishes /diagnostics too)
