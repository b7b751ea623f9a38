"""Topic names and QoS profiles of training over topics.

======================================  ===================================  ======================
topic                                   type                                 QoS
======================================  ===================================  ======================
``<worker ns>/klsac/transitions``       klsac_interfaces/Transition          reliable, keep-last
                                                                             ``TRANSITION_DEPTH``
``/klsac/policy/weights``               klsac_interfaces/PolicyWeights       reliable,
                                                                             transient_local, depth 1
``/klsac/trainer/progress``             klsac_interfaces/TrainerProgress     reliable, depth 10
``/diagnostics``                        diagnostic_msgs/DiagnosticArray      reliable, depth 10
======================================  ===================================  ======================

Transitions are reliable with a deep keep-last history on both ends: a backlog of up to
``TRANSITION_DEPTH`` transitions (10 s at the 10k/s ingestion goal, over half an hour of
two workers acting at 24 Hz) is buffered by DDS instead of dropped while the trainer is
busy (with depth 10,000 a 30,000-message burst at full publisher speed lost ~1 %). Every
transition carries a per-worker ``seq``, so any loss would still be counted, never silent.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "DIAGNOSTICS_TOPIC",
    "PROGRESS_QOS",
    "PROGRESS_TOPIC",
    "TRANSITION_DEPTH",
    "TRANSITIONS_TOPIC",
    "WEIGHTS_QOS",
    "WEIGHTS_TOPIC",
    "transition_qos",
    "worker_topic",
]

#: Relative name: an acting node in namespace ``/w0`` publishes ``/w0/klsac/transitions``.
TRANSITIONS_TOPIC = "klsac/transitions"
WEIGHTS_TOPIC = "/klsac/policy/weights"
PROGRESS_TOPIC = "/klsac/trainer/progress"
DIAGNOSTICS_TOPIC = "/diagnostics"

#: Keep-last depth of the transition topic (publisher and subscription). Memory grows with
#: the backlog only (FastDDS allocates history entries on demand): ~0.4 KB per queued
#: 15-D transition.
TRANSITION_DEPTH = 100_000


def transition_qos(depth: int = TRANSITION_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth`` (same profile on both ends)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


#: Latest weights only, kept for late joiners.
WEIGHTS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: Trainer progress (lock-step acting waits on it); the latest is kept for late joiners.
PROGRESS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def worker_topic(worker_id: str, topic: str = TRANSITIONS_TOPIC) -> str:
    """Absolute name of a worker's relative ``topic`` (worker ``w0`` -> ``/w0/klsac/transitions``)."""
    ns = worker_id.strip("/")
    return f"/{ns}/{topic}" if ns else f"/{topic}"
