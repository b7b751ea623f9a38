"""Stamp synchroniser and fault-condition bookkeeping (pure Python)."""

from __future__ import annotations

import pytest

from perception.status import CONDITIONS, ConditionTracker
from perception.sync import StampSynchronizer


def test_exact_stamps_pair_in_either_order() -> None:
    s: StampSynchronizer[str, str] = StampSynchronizer(0.01, 5)
    assert s.add_a(1.0, "c1") is None
    assert s.add_b(1.0, "d1") == (1.0, "c1", 1.0, "d1")
    assert s.add_b(2.0, "d2") is None
    assert s.add_a(2.0, "c2") == (2.0, "c2", 2.0, "d2")
    assert len(s) == 0 and s.stats.matched == 2


def test_tolerance_and_closest_match() -> None:
    s: StampSynchronizer[str, str] = StampSynchronizer(0.02, 5)
    s.add_a(1.000, "c1")
    s.add_a(1.033, "c2")
    assert s.add_b(1.05, "d") == (1.033, "c2", 1.05, "d")  # closest within tolerance
    assert s.stats.dropped_a == 1  # c1 is older than the match: discarded
    assert s.add_b(2.0, "far") is None
    assert s.add_a(2.03, "late") is None  # 30 ms > 20 ms tolerance


def test_queues_are_bounded() -> None:
    s: StampSynchronizer[int, int] = StampSynchronizer(0.001, 3)
    for k in range(10):
        s.add_a(float(k), k)
    assert len(s) == 3 and s.stats.dropped_a == 7
    assert s.add_b(9.0, 9) == (9.0, 9, 9.0, 9)
    assert s.stats.dropped_a == 9  # 7 and 8 were older than the match


def test_no_pair_is_emitted_twice_and_older_depth_dropped() -> None:
    s: StampSynchronizer[str, str] = StampSynchronizer(0.0, 5)
    s.add_b(1.0, "d1")
    s.add_b(2.0, "d2")
    assert s.add_a(2.0, "c2") == (2.0, "c2", 2.0, "d2")
    assert s.add_a(1.0, "c1") is None  # d1 was dropped with the match on 2.0
    assert s.stats.dropped_b == 1


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        StampSynchronizer(-1.0, 3)
    with pytest.raises(ValueError):
        StampSynchronizer(0.1, 0)


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_condition_logged_once_then_throttled_then_recovery() -> None:
    clock = _Clock()
    tr = ConditionTracker(throttle_s=10.0, clock=clock)
    assert tr.raise_("marker_lost", "a") is True
    clock.t = 1.0
    assert [tr.raise_("marker_lost", "b") for _ in range(100)] == [False] * 100
    assert tr.conditions["marker_lost"].count == 101 and tr.conditions["marker_lost"].detail == "b"
    clock.t = 11.5
    assert tr.raise_("marker_lost") is True  # throttle period elapsed
    assert tr.active() == ["marker_lost"] and tr.level() == CONDITIONS["marker_lost"][0]
    assert tr.clear("marker_lost") is True and tr.clear("marker_lost") is False
    assert tr.level() == 0
    assert tr.raise_("marker_lost") is True  # a new episode logs again at once
    assert tr.conditions["marker_lost"].total == 103


def test_level_is_worst_active() -> None:
    tr = ConditionTracker()
    tr.raise_("marker_lost")
    tr.raise_("size_mismatch")
    assert tr.level() == 2
    assert tr.clear_all(("size_mismatch", "depth_invalid")) == ["size_mismatch"]
    assert tr.level() == 1
