"""Token-bucket rate limit for the nodes' services (pure, no ROS).

Anyone on the DDS domain can call a node's services; a service that resets the simulator,
writes a checkpoint or arms the robot must not be drivable at thousands of calls per
second. :class:`RateLimiter` admits ``burst`` calls at once and ``rate`` per second
sustained; a refused call is answered ``success=False`` by the node (and counted).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

__all__ = ["RateLimiter"]


class RateLimiter:
    """Token bucket: ``burst`` tokens, refilled at ``rate`` per second.

    Args:
        rate: sustained calls per second (> 0).
        burst: calls admitted back to back (>= 1).
        clock: seconds, monotonic (injectable for tests).

    Raises:
        ValueError: non-positive rate or burst < 1.
    """

    def __init__(self, rate: float, burst: int = 1, clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate: must be a finite number > 0, got {rate!r}")
        if int(burst) < 1:
            raise ValueError(f"burst: must be >= 1, got {burst!r}")
        self.rate, self.burst = float(rate), int(burst)
        self._clock = clock
        self._tokens = float(burst)
        self._t = clock()
        self._lock = threading.Lock()
        self.refused = 0

    def allow(self) -> bool:
        """Take a token if one is there (thread-safe); False counts a refusal."""
        with self._lock:
            now = self._clock()
            self._tokens = min(float(self.burst), self._tokens + (now - self._t) * self.rate)
            self._t = now
            if self._tokens >= 1.0:
                self._tokens -= 1.0
                return True
            self.refused += 1
            return False
