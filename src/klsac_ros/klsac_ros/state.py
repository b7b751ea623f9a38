"""State assembly and input pairing for the policy node (pure, no ROS graph).

The policy node keeps the latest value of each input (joint positions, gripper centre,
object, target, obstacles, task status) in an :class:`InputCache`. When a ``/joint_states``
message triggers a decision, :func:`pair_inputs` says whether the other inputs belong to
that state:

* **exact** inputs (lock-step mode: everything the simulator publishes per step) must
  carry the trigger's header stamp; an older one means "wait for it" until a deadline,
  then "stale";
* **latest** inputs (real time; perception) must have been received within ``timeout``
  and, when both stamps are set, be at most ``max_lag`` older than the trigger; an exact
  stamp match is still waited for during ``prefer_exact_wait``.

Times are integer nanoseconds: stamps from message headers (ROS or sim time), receipt
times from a monotonic clock. No wall-clock jump can fake freshness.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from klsac_common.geometry import quaternion_to_rotation
from ur5_sim_bridge.envs.kinematics import T_BASELINK_BASE, TCP_OFFSET
from ur5_sim_bridge.envs.task import (
    CameraGripper,  # one home, shared with the env (observe_camera_gripper)
    HeldObject,  # one home, shared with the env (observe_held_object)
)

__all__ = [
    "CameraGripper",
    "FrameError",
    "HeldObject",
    "InputCache",
    "InputRule",
    "Pairing",
    "PairingResult",
    "Sample",
    "gripper_from_tool_pose",
    "point_in_pose",
    "pair_inputs",
    "to_base_link",
]

#: Frames a position may be given in without tf2: UR's ``base`` is ``base_link`` turned by
#: pi about z (ur_description).
_FRAME_TRANSFORMS: dict[str, NDArray[np.float64]] = {
    "base_link": np.eye(4),
    "base": T_BASELINK_BASE,
}


class FrameError(ValueError):
    """A pose is in a frame the node cannot transform without tf2."""


def to_base_link(points: ArrayLike, frame_id: str) -> NDArray[np.float64]:
    """Express points (shape (3,) or (n, 3)) given in ``frame_id`` in ``base_link``.

    Only ``base_link`` and ``base`` are known (an empty frame id is read as ``base_link``).

    Raises:
        FrameError: any other frame.
    """
    t = _FRAME_TRANSFORMS.get(frame_id or "base_link")
    if t is None:
        raise FrameError(f"frame {frame_id!r} is not one of {sorted(_FRAME_TRANSFORMS)}")
    p = np.asarray(points, dtype=np.float64)
    return p @ t[:3, :3].T + t[:3, 3]


def gripper_from_tool_pose(
    position: ArrayLike, quat_xyzw: ArrayLike, frame_id: str, tcp_offset: float = TCP_OFFSET
) -> NDArray[np.float64]:
    """Gripper centre ``g`` in base_link from a tool-flange pose (``/tcp_pose_broadcaster/pose``).

    The UR driver publishes the flange (tool0) pose in ``base``; the gripper centre is
    ``tcp_offset`` metres along the flange's z axis (0 if the robot's TCP is already set to
    the gripper centre on the teach pendant).
    """
    return point_in_pose(position, quat_xyzw, frame_id, (0.0, 0.0, tcp_offset))


def point_in_pose(
    position: ArrayLike, quat_xyzw: ArrayLike, frame_id: str, offset: ArrayLike
) -> NDArray[np.float64]:
    """The point ``offset`` (coordinates in the pose's own frame) of a pose in ``frame_id``,
    in base_link: ``p + R offset``. The tool flange's gripper centre (``(0, 0, tcp_offset)``)
    and the gripper centre from the pose of a marker on the gripper (``policy_node``
    ``gripper_source: camera``, ``gripper_marker_offset``)."""
    off = np.asarray(offset, dtype=np.float64)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset: must be 3 finite numbers, got {offset!r}")
    rot = quaternion_to_rotation(quat_xyzw)
    p = np.asarray(position, dtype=np.float64) + rot @ off
    return to_base_link(p, frame_id)


@dataclass(frozen=True)
class Sample:
    """Latest value of one input.

    Attributes:
        value: the parsed value (float64 array).
        stamp_ns: header stamp [ns] (0 = unstamped).
        received_ns: monotonic receipt time [ns].
    """

    value: NDArray[np.float64]
    stamp_ns: int
    received_ns: int


class InputCache:
    """Latest valid sample of each named input; an invalid message clears its input."""

    def __init__(self, names: Iterable[str]) -> None:
        self._samples: dict[str, Sample | None] = {n: None for n in names}
        self._invalid: dict[str, str] = {}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._samples)

    def update(self, name: str, value: ArrayLike, stamp_ns: int, received_ns: int) -> Sample:
        """Store a value; a non-finite one invalidates the input instead (returns the old one).

        Raises:
            KeyError: unknown input name.
            ValueError: the value contains NaN/inf (the input is then invalid until the next
                finite value arrives).
        """
        if name not in self._samples:
            raise KeyError(name)
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            self.invalidate(name, "nan")
            raise ValueError(f"{name} contains NaN/inf")
        sample = Sample(arr, int(stamp_ns), int(received_ns))
        self._samples[name] = sample
        self._invalid.pop(name, None)
        return sample

    def invalidate(self, name: str, reason: str) -> None:
        """Forget the input's value: no decision uses it until a valid one arrives."""
        self._samples[name] = None
        self._invalid[name] = reason

    def forget_older(self, name: str, stamp_ns: int) -> bool:
        """Drop the input's sample if it is stamped before ``stamp_ns`` (e.g. it belongs to
        the previous episode); the input is then missing, not invalid. Returns True if dropped."""
        sample = self._samples[name]
        if sample is not None and sample.stamp_ns < stamp_ns:
            self._samples[name] = None
            return True
        return False

    def get(self, name: str) -> Sample | None:
        return self._samples[name]

    def invalid_reason(self, name: str) -> str | None:
        return self._invalid.get(name)


@dataclass(frozen=True)
class InputRule:
    """How an input must relate to the triggering state.

    Attributes:
        exact: the input must carry the trigger's stamp (lock-step).
        timeout_ns: maximum receipt age [ns] (watchdog) for non-exact inputs; for exact ones,
            how long after the trigger's receipt to wait for the matching stamp.
        max_lag_ns: maximum ``trigger stamp - input stamp`` [ns] for non-exact inputs
            (None: not checked; also skipped when either stamp is 0).
        prefer_exact_wait_ns: for non-exact inputs, how long after the trigger's receipt
            to wait for a sample with the trigger's own stamp before using an older one.
    """

    exact: bool = False
    timeout_ns: int = 500_000_000
    max_lag_ns: int | None = None
    prefer_exact_wait_ns: int = 0


class Pairing(enum.Enum):
    """Verdict of :func:`pair_inputs`."""

    READY = "ready"  #: every input belongs to the trigger: decide now
    WAIT = "wait"  #: some input may still arrive: check again later
    STALE = "stale"  #: give up on this trigger: no command


@dataclass(frozen=True)
class PairingResult:
    verdict: Pairing
    reason: str = ""
    values: Mapping[str, NDArray[np.float64]] | None = None


def pair_inputs(
    cache: InputCache,
    rules: Mapping[str, InputRule],
    trigger_stamp_ns: int,
    trigger_received_ns: int,
    now_ns: int,
) -> PairingResult:
    """Decide whether the cached inputs can be combined with the triggering state.

    Args:
        cache: latest samples.
        rules: one rule per required input (inputs absent from ``rules`` are ignored).
        trigger_stamp_ns: header stamp of the triggering ``/joint_states``.
        trigger_received_ns: when it was received (monotonic).
        now_ns: current monotonic time.

    Returns:
        READY with the values, WAIT (come back later) or STALE with a reason such as
        ``"stale:object"``, ``"missing:target"``, ``"nan:joints"`` or ``"newer:status"``.
    """
    waited = now_ns - trigger_received_ns
    values: dict[str, NDArray[np.float64]] = {}
    wait_reason = ""
    for name, rule in rules.items():
        sample = cache.get(name)
        if sample is None:
            invalid = cache.invalid_reason(name)
            if invalid is not None:
                return PairingResult(Pairing.STALE, f"{invalid}:{name}")
            if waited < rule.timeout_ns:
                wait_reason = wait_reason or f"missing:{name}"
                continue
            return PairingResult(Pairing.STALE, f"missing:{name}")
        if rule.exact:
            if sample.stamp_ns == trigger_stamp_ns:
                values[name] = sample.value
            elif sample.stamp_ns > trigger_stamp_ns:
                # A newer state exists: this trigger is outdated.
                return PairingResult(Pairing.STALE, f"newer:{name}")
            elif waited < rule.timeout_ns:
                wait_reason = wait_reason or f"waiting:{name}"
            else:
                return PairingResult(Pairing.STALE, f"stale:{name}")
            continue
        age = now_ns - sample.received_ns
        if age > rule.timeout_ns:
            return PairingResult(Pairing.STALE, f"stale:{name}")
        both_stamped = sample.stamp_ns > 0 and trigger_stamp_ns > 0
        if both_stamped and sample.stamp_ns < trigger_stamp_ns and waited < rule.prefer_exact_wait_ns:
            wait_reason = wait_reason or f"waiting:{name}"
            continue
        if rule.max_lag_ns is not None and both_stamped and trigger_stamp_ns - sample.stamp_ns > rule.max_lag_ns:
            if waited < rule.prefer_exact_wait_ns:
                wait_reason = wait_reason or f"waiting:{name}"
                continue
            return PairingResult(Pairing.STALE, f"stale:{name}")
        values[name] = sample.value
    if wait_reason:
        return PairingResult(Pairing.WAIT, wait_reason)
    return PairingResult(Pairing.READY, "", values)
