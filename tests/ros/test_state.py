"""Input pairing / freshness rules of the policy node (pure)."""

from __future__ import annotations

import numpy as np
import pytest

from klsac_ros.state import InputCache, InputRule, Pairing, pair_inputs, to_base_link

MS = 1_000_000


def _cache(**stamps: int) -> InputCache:
    c = InputCache(["joints", "object", "target", "status"])
    for name, stamp in stamps.items():
        c.update(name, np.zeros(3), stamp, 0)
    return c


def test_exact_inputs_ready_when_stamps_match() -> None:
    c = _cache(object=5, target=5)
    rules = {"object": InputRule(exact=True), "target": InputRule(exact=True)}
    r = pair_inputs(c, rules, 5, 0, 1 * MS)
    assert r.verdict is Pairing.READY and set(r.values or {}) == {"object", "target"}


def test_exact_input_older_waits_then_goes_stale() -> None:
    c = _cache(object=4, target=5)
    rules = {"object": InputRule(exact=True, timeout_ns=100 * MS), "target": InputRule(exact=True)}
    assert pair_inputs(c, rules, 5, 0, 10 * MS).verdict is Pairing.WAIT
    r = pair_inputs(c, rules, 5, 0, 200 * MS)
    assert r.verdict is Pairing.STALE and r.reason == "stale:object"


def test_exact_input_newer_makes_trigger_outdated() -> None:
    r = pair_inputs(_cache(object=6), {"object": InputRule(exact=True)}, 5, 0, 0)
    assert r.verdict is Pairing.STALE and r.reason == "newer:object"


def test_missing_waits_until_timeout() -> None:
    c = _cache()
    rules = {"object": InputRule(timeout_ns=50 * MS)}
    assert pair_inputs(c, rules, 5, 0, 10 * MS).verdict is Pairing.WAIT
    assert pair_inputs(c, rules, 5, 0, 60 * MS).reason == "missing:object"


def test_latest_input_receipt_age_watchdog() -> None:
    c = InputCache(["object"])
    c.update("object", np.zeros(3), 0, received_ns=0)
    rule = {"object": InputRule(timeout_ns=100 * MS)}
    assert pair_inputs(c, rule, 0, 50 * MS, 50 * MS).verdict is Pairing.READY
    r = pair_inputs(c, rule, 0, 150 * MS, 150 * MS)
    assert r.verdict is Pairing.STALE and r.reason == "stale:object"


def test_latest_input_stamp_lag_and_prefer_exact_wait() -> None:
    c = InputCache(["object"])
    c.update("object", np.zeros(3), 100 * MS, received_ns=0)
    lagging = {"object": InputRule(timeout_ns=10**12, max_lag_ns=50 * MS)}
    assert pair_inputs(c, lagging, 140 * MS, 0, 0).verdict is Pairing.READY
    assert pair_inputs(c, lagging, 200 * MS, 0, 0).reason == "stale:object"
    waiting = {"object": InputRule(timeout_ns=10**12, max_lag_ns=10**12, prefer_exact_wait_ns=30 * MS)}
    assert pair_inputs(c, waiting, 140 * MS, 0, 10 * MS).verdict is Pairing.WAIT
    assert pair_inputs(c, waiting, 140 * MS, 0, 40 * MS).verdict is Pairing.READY


def test_nan_invalidates_until_next_valid_value() -> None:
    c = InputCache(["joints"])
    c.update("joints", np.zeros(6), 1, 0)
    with pytest.raises(ValueError):
        c.update("joints", [np.nan] * 6, 2, 0)
    assert c.get("joints") is None and c.invalid_reason("joints") == "nan"
    r = pair_inputs(c, {"joints": InputRule()}, 2, 0, 0)
    assert r.verdict is Pairing.STALE and r.reason == "nan:joints"
    c.update("joints", np.ones(6), 3, 0)
    assert c.invalid_reason("joints") is None


def test_forget_older_drops_previous_episode_pose() -> None:
    c = _cache(object=5)
    assert not c.forget_older("object", 5)
    assert c.forget_older("object", 6)
    assert pair_inputs(c, {"object": InputRule(timeout_ns=MS)}, 6, 0, 0).verdict is Pairing.WAIT


def test_to_base_link() -> None:
    np.testing.assert_array_equal(to_base_link([1.0, 2.0, 3.0], ""), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(to_base_link([[1.0, 2.0, 3.0]], "base"), [[-1.0, -2.0, 3.0]])


def test_held_object_moves_with_the_gripper_while_hidden() -> None:
    """Hand example: cube seen at b0 while approaching, grasped with the gripper 1 cm above its
    centre, carried 10 cm along x and 5 cm up with the marker hidden, released, seen again."""
    from klsac_ros.state import HeldObject

    held = HeldObject()
    b0 = np.array([0.5, 0.1, 0.02])
    g = np.array([0.5, 0.1, 0.12])
    np.testing.assert_array_equal(held.position(False, g, b0, fresh=True), b0)  # not held: as perceived
    np.testing.assert_array_equal(held.position(False, g, b0, fresh=False), b0)  # hidden, never held: last pose
    g_grasp = b0 + np.array([0.0, 0.0, 0.01])
    np.testing.assert_array_equal(held.position(True, g_grasp, b0, fresh=False), b0)  # first held state
    g_moved = g_grasp + np.array([0.10, 0.0, 0.05])
    np.testing.assert_allclose(held.position(True, g_moved, b0, fresh=False), b0 + [0.10, 0.0, 0.05], atol=1e-15)
    # the first state after the release (the arm stood still while the fingers opened): the cube
    # rests there, and stays there while the gripper retreats with the marker still hidden
    placed = b0 + np.array([0.10, 0.0, 0.05])
    np.testing.assert_allclose(held.position(False, g_moved, b0, fresh=False), placed, atol=1e-15)
    g_up = g_moved + np.array([0.0, 0.0, 0.05])
    np.testing.assert_allclose(held.position(False, g_up, b0, fresh=False), placed, atol=1e-15)
    np.testing.assert_allclose(held.position(False, g_up + 0.01, b0, fresh=False), placed, atol=1e-15)
    seen = np.array([0.601, 0.1, 0.02])  # the camera sees it again: perception wins
    np.testing.assert_array_equal(held.position(False, g_up, seen, fresh=True), seen)
    np.testing.assert_array_equal(held.position(False, g_up, seen, fresh=False), seen)
    held.position(True, g_moved, seen, fresh=True)  # a fresh sighting while held anchors the offset
    np.testing.assert_allclose(held.position(True, g_moved + [0.01, 0, 0], seen, fresh=False), seen + [0.01, 0, 0])
    held.reset()
    assert held.offset is None and held.released_at is None

