"""Approximate-time pairing of colour and depth frames (a small ``message_filters`` stand-in).

realsense-ros stamps the aligned depth with the colour frame's stamp, so exact matches are
the norm; a tolerance covers drivers that stamp them independently.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["StampSynchronizer", "SyncStats"]

A = TypeVar("A")
B = TypeVar("B")


@dataclass
class SyncStats:
    """Counters of a :class:`StampSynchronizer`."""

    matched: int = 0
    dropped_a: int = 0  #: colour frames evicted unmatched
    dropped_b: int = 0  #: depth frames evicted unmatched


class StampSynchronizer(Generic[A, B]):
    """Pairs items from two streams whose stamps differ by at most ``tolerance_s``.

    Each stream keeps at most ``queue_size`` unmatched items (oldest evicted). When an item
    arrives, the closest-stamped item of the other queue within tolerance is taken; it and
    everything older in both queues is discarded (pairs come out in stamp order, at most once).

    Args:
        tolerance_s: largest accepted stamp difference (seconds, >= 0).
        queue_size: per-stream bound (>= 1).
    """

    def __init__(self, tolerance_s: float = 0.01, queue_size: int = 5) -> None:
        if tolerance_s < 0 or queue_size < 1:
            raise ValueError("tolerance_s must be >= 0 and queue_size >= 1")
        self.tolerance_s = tolerance_s
        self.queue_size = queue_size
        self._a: deque[tuple[float, A]] = deque()
        self._b: deque[tuple[float, B]] = deque()
        self.stats = SyncStats()

    def __len__(self) -> int:
        return len(self._a) + len(self._b)

    def clear(self) -> None:
        self._a.clear()
        self._b.clear()

    def add_a(self, stamp: float, item: A) -> tuple[float, A, float, B] | None:
        """Add a stream-A item (colour); returns ``(stamp_a, a, stamp_b, b)`` on a match."""
        j = self._closest(self._b, stamp)
        if j is None:
            self._push(self._a, stamp, item, "a")
            return None
        stamp_b, b = self._b[j]
        self._drop_upto(self._b, j, "b")
        self._drop_older(self._a, stamp, "a")
        self.stats.matched += 1
        return stamp, item, stamp_b, b

    def add_b(self, stamp: float, item: B) -> tuple[float, A, float, B] | None:
        """Add a stream-B item (depth); returns ``(stamp_a, a, stamp_b, b)`` on a match."""
        j = self._closest(self._a, stamp)
        if j is None:
            self._push(self._b, stamp, item, "b")
            return None
        stamp_a, a = self._a[j]
        self._drop_upto(self._a, j, "a")
        self._drop_older(self._b, stamp, "b")
        self.stats.matched += 1
        return stamp_a, a, stamp, item

    # -- internals -------------------------------------------------------------------------
    def _closest(self, q: deque, stamp: float) -> int | None:
        best, best_dt = None, self.tolerance_s
        for k, (s, _) in enumerate(q):
            dt = abs(s - stamp)
            if dt <= best_dt:
                best, best_dt = k, dt
        return best

    def _count(self, which: str, n: int) -> None:
        if which == "a":
            self.stats.dropped_a += n
        else:
            self.stats.dropped_b += n

    def _push(self, q: deque, stamp: float, item: object, which: str) -> None:
        q.append((stamp, item))
        while len(q) > self.queue_size:
            q.popleft()
            self._count(which, 1)

    def _drop_upto(self, q: deque, j: int, which: str) -> None:
        """Remove entries 0..j (j is the matched one; earlier ones are counted as dropped)."""
        for _ in range(j):
            q.popleft()
            self._count(which, 1)
        q.popleft()

    def _drop_older(self, q: deque, stamp: float, which: str) -> None:
        while q and q[0][0] < stamp:
            q.popleft()
            self._count(which, 1)
