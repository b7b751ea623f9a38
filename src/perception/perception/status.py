"""Fault-condition bookkeeping for the node: log once per condition (throttled), report all.

Pure Python so the log-once/throttle rules are unit-tested without rclpy.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["CONDITIONS", "Condition", "ConditionTracker"]

#: condition name -> (severity, short description). Severity: 1 = WARN, 2 = ERROR
#: (``diagnostic_msgs/DiagnosticStatus`` levels).
CONDITIONS: dict[str, tuple[int, str]] = {
    "no_camera_info": (1, "no valid camera_info received yet"),
    "invalid_camera_info": (2, "camera_info invalid (NaN, zeros or non-positive focal length)"),
    "unsupported_encoding": (2, "unsupported image encoding"),
    "bad_image": (2, "image message malformed (size/step/data)"),
    "size_mismatch": (2, "colour, depth and camera_info sizes differ"),
    "not_calibrated": (1, "camera not calibrated (calibration marker not seen yet)"),
    "calibration_failed": (1, "calibration marker seen but its pose could not be measured"),
    "marker_lost": (1, "object marker not detected"),
    "depth_invalid": (1, "no valid depth at the object marker"),
    "stale_input": (2, "no synchronised colour/depth pair recently"),
    "incompatible_qos": (2, "an input publisher offers incompatible QoS (see input_reliability)"),
    "processing_error": (2, "unexpected error while processing a frame"),
}


@dataclass
class Condition:
    """State of one condition."""

    active: bool = False
    count: int = 0  #: frames on which it occurred since it became active
    total: int = 0  #: frames on which it ever occurred
    detail: str = ""
    last_logged: float = float("-inf")


class ConditionTracker:
    """Tracks :data:`CONDITIONS`; decides when a condition is worth a log line.

    ``raise_(name, detail)`` returns True when the caller should log: the first time the
    condition becomes active, then at most every ``throttle_s`` while it stays active.
    ``clear(name)`` returns True when an active condition clears (log the recovery once).

    Args:
        throttle_s: minimum time between repeated logs of one active condition.
        clock: monotonic time source (seconds); injectable for tests.
    """

    def __init__(self, throttle_s: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.throttle_s = throttle_s
        self._clock = clock
        self.conditions: dict[str, Condition] = {name: Condition() for name in CONDITIONS}

    def raise_(self, name: str, detail: str = "") -> bool:
        c = self.conditions[name]
        now = self._clock()
        c.detail = detail
        c.count += 1
        c.total += 1
        first = not c.active
        c.active = True
        if first or now - c.last_logged >= self.throttle_s:
            c.last_logged = now
            return True
        return False

    def clear(self, name: str) -> bool:
        c = self.conditions[name]
        was = c.active
        c.active, c.count, c.detail = False, 0, ""
        return was

    def clear_all(self, names: tuple[str, ...]) -> list[str]:
        """Clear several; returns those that were active."""
        return [n for n in names if self.clear(n)]

    def active(self) -> list[str]:
        return [n for n, c in self.conditions.items() if c.active]

    def level(self) -> int:
        """Worst severity among active conditions (0 = OK)."""
        return max((CONDITIONS[n][0] for n in self.active()), default=0)
