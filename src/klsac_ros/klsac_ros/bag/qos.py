"""QoS choice for recording and replay, and conversion to the bag's QoS records.

The rules follow ``ros2 bag``: the recorder subscribes reliably only when every publisher
offers reliability (a reliable subscription does not match a best-effort publisher), and
transient-local only when every publisher is transient-local; the player offers what the
recorded publishers offered, with the same two rules.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

__all__ = [
    "to_bag_qos",
    "subscription_qos",
    "publisher_qos",
]

_NS = 1_000_000_000


def _time(duration: Any) -> QosTime:
    """rclpy ``Duration`` (or nanoseconds) -> bag ``{sec, nsec}`` (infinite stays 2**63-1 ns)."""
    ns = int(duration.nanoseconds if isinstance(duration, Duration) else duration)
    return QosTime(ns // _NS, ns % _NS)


def _policy(value: Any, rclpy_enum: Any, bag_enum: Any) -> Any:
    """Map an rclpy policy (enum or the int that graph queries return) to the bag enum by name."""
    try:
        name = rclpy_enum(int(value)).name
    except ValueError:
        return bag_enum.UNKNOWN
    return bag_enum[name] if name in bag_enum.__members__ else bag_enum.UNKNOWN


def to_bag_qos(profile: QoSProfile) -> Qos:
    """Convert an rclpy QoS profile (e.g. a publisher's, from the graph) to a bag QoS record."""
    return Qos(
        history=_policy(profile.history, HistoryPolicy, QosHistory),
        depth=int(profile.depth),
        reliability=_policy(profile.reliability, ReliabilityPolicy, QosReliability),
        durability=_policy(profile.durability, DurabilityPolicy, QosDurability),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=_policy(profile.liveliness, LivelinessPolicy, QosLiveliness),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _all_reliable(reliabilities: Sequence[str]) -> bool:
    return all(r != "BEST_EFFORT" for r in reliabilities)


def _all_transient_local(durabilities: Sequence[str]) -> bool:
    return bool(durabilities) and all(d == "TRANSIENT_LOCAL" for d in durabilities)


def subscription_qos(publishers: Iterable[QoSProfile], depth: int) -> QoSProfile:
    """QoS to record a topic with, matching all of its publishers' offered profiles.

    Args:
        publishers: the publishers' QoS (``get_publishers_info_by_topic(...).qos_profile``).
        depth: history depth of the recording subscription.
    """
    profiles = list(publishers)
    rel = [ReliabilityPolicy(int(p.reliability)).name for p in profiles]
    dur = [DurabilityPolicy(int(p.durability)).name for p in profiles]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if _all_reliable(rel) else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if _all_transient_local(dur) else DurabilityPolicy.VOLATILE
        ),
    )


def publisher_qos(offered: Iterable[Qos], depth: int) -> QoSProfile:
    """QoS to replay a topic with, from the profiles its recorded publishers offered.

    Args:
        offered: the bag's ``offered_qos_profiles`` of the topic (may be empty).
        depth: history depth of the replay publisher.
    """
    profiles = list(offered)
    rel = [q.reliability.name for q in profiles]
    dur = [q.durability.name for q in profiles]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if _all_reliable(rel) else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if _all_transient_local(dur) else DurabilityPolicy.VOLATILE
        ),
    )
