"""Safety clamp of the joint increments (pure)."""

from __future__ import annotations

import numpy as np
import pytest

from klsac_ros.safety import SafetyLimits, box_violation, clamp_increment, trajectory_duration
from ur5_sim_bridge.envs.kinematics import HOME_Q, JOINT_LOWER, JOINT_UPPER, gripper_centre

LIMITS = SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER)


def test_inside_limits_unchanged_and_bitwise_like_the_env() -> None:
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = HOME_Q + rng.uniform(-1, 1, 6)
        a = rng.uniform(-1, 1, 6)
        res = clamp_increment(q, a * 0.12, LIMITS, gripper_centre)
        # ur5_sim_bridge.envs.UR5GraspEnv.step computes q + a * max_joint_step
        np.testing.assert_array_equal(res.target, q + a * 0.12)
        assert res.clamped == ()


def test_step_clamp() -> None:
    res = clamp_increment(HOME_Q, [1.0, -1.0, 0.05, 0.0, 0.0, 0.0], LIMITS)
    np.testing.assert_allclose(res.delta, [0.12, -0.12, 0.05, 0, 0, 0])
    assert res.clamped == ("step",)


def test_joint_limits() -> None:
    q = np.array([2 * np.pi - 0.01, 0, np.pi - 0.05, 0, 0, 0])
    res = clamp_increment(q, [0.1, 0, 0.1, 0, 0, 0], LIMITS)
    assert np.all(res.target <= JOINT_UPPER)
    np.testing.assert_allclose(res.target[[0, 2]], [2 * np.pi, np.pi])
    assert "joint_limits" in res.clamped


def test_workspace_box_shortens_the_step() -> None:
    g0 = gripper_centre(HOME_Q)
    box = SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER, g0 - 0.01, g0 + 0.01)
    delta = np.array([0.1, 0.1, -0.1, 0.0, 0.0, 0.0])
    res = clamp_increment(HOME_Q, delta, box, gripper_centre)
    assert "workspace" in res.clamped
    assert box_violation(gripper_centre(res.target), box.workspace_min, box.workspace_max) <= 1e-9
    # same direction, shorter
    s = res.delta[:3] / delta[:3]
    assert np.allclose(s, s[0]) and 0 <= s[0] < 1
    np.testing.assert_array_equal(res.delta[3:], 0.0)


def test_outside_box_may_only_move_back() -> None:
    g0 = gripper_centre(HOME_Q)
    box = SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER, g0 + 0.05, g0 + 0.1)
    v0 = box_violation(g0, box.workspace_min, box.workspace_max)
    for delta in (np.full(6, 0.1), np.full(6, -0.1)):
        res = clamp_increment(HOME_Q, delta, box, gripper_centre)
        assert box_violation(gripper_centre(res.target), box.workspace_min, box.workspace_max) <= v0 + 1e-9


def test_non_finite_rejected() -> None:
    with pytest.raises(ValueError):
        clamp_increment(HOME_Q, [np.nan] * 6, LIMITS)
    with pytest.raises(ValueError):
        clamp_increment(np.zeros(5), np.zeros(5), LIMITS)


def test_trajectory_duration_respects_velocity() -> None:
    assert trajectory_duration([0.12, -0.3, 0], np.pi) == pytest.approx(0.3 / np.pi)
    assert trajectory_duration([0.12], np.pi, 0.5) == pytest.approx(0.24 / np.pi)
    assert trajectory_duration([0.0], np.pi, 1.0, 0.1) == 0.1
    with pytest.raises(ValueError):
        trajectory_duration([0.1], 0.0)


def test_random_states_up_to_1_3x_the_limits_never_give_an_unsafe_target() -> None:
    """Issue 16 #2: 1,000 random states up to 1.3x the joint limits and increments up to
    +-1e6: either no command (StateOutsideLimitsError, exactly when a joint is more than the
    tolerance outside) or a target inside the limits within max_delta + tolerance of the
    measured state, also with a workspace box."""
    from klsac_ros.safety import StateOutsideLimitsError

    rng = np.random.default_rng(16)
    g0 = gripper_centre(HOME_Q)
    boxed = SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER, g0 - 0.3, g0 + 0.3)
    refused = commanded = 0
    for i in range(1000):
        limits = boxed if i % 2 else LIMITS
        q = rng.uniform(1.3 * JOINT_LOWER, 1.3 * JOINT_UPPER)
        if i % 3 == 0:  # near a limit: inside, within the tolerance, or just beyond it
            j = rng.integers(6)
            q[j] = JOINT_UPPER[j] + rng.uniform(-0.1, 0.1)
        delta = rng.uniform(-1, 1, 6) * 10.0 ** rng.integers(-2, 7)
        outside = np.maximum(JOINT_LOWER - q, 0) + np.maximum(q - JOINT_UPPER, 0)
        try:
            res = clamp_increment(q, delta, limits, gripper_centre)
        except StateOutsideLimitsError as err:
            assert np.any(outside > limits.limit_tolerance), q
            assert "jog the arm back" in str(err)
            refused += 1
            continue
        commanded += 1
        assert np.all(outside <= limits.limit_tolerance)
        assert np.all(res.target >= JOINT_LOWER) and np.all(res.target <= JOINT_UPPER), (q, res.target)
        assert np.all(np.abs(res.target - q) <= 0.12 + limits.limit_tolerance + 1e-12), (q, res.target)
        np.testing.assert_allclose(res.delta, res.target - q)
    assert refused > 100 and commanded > 100  # both branches exercised


def test_overshoot_within_the_tolerance_is_taken_at_the_limit() -> None:
    q = HOME_Q.copy()
    q[2] = np.pi + 0.03  # the sim overshoots a limit by up to 0.03 rad
    res = clamp_increment(q, np.full(6, 0.12), LIMITS, gripper_centre, gripper_centre(q))
    assert res.target[2] == np.pi and "joint_limits" in res.clamped
    with pytest.raises(ValueError, match="limit_tolerance"):
        SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER, limit_tolerance=-1.0)


def test_position_streamer_keeps_every_setpoint_under_the_velocity_limit() -> None:
    """Random targets and measured states: consecutive setpoints (and the first from where
    the stream starts) never move a joint faster than limit * scale / rate; the last setpoint
    of a stream is the target exactly; the motion is a straight line in joint space."""
    from klsac_ros.safety import PositionStreamer

    rng = np.random.default_rng(5)
    rate, limit, scale = 125.0, np.pi, 0.5
    max_step = limit * scale / rate
    s = PositionStreamer(rate, limit, scale)
    q = np.array(HOME_Q, dtype=np.float64)
    start = q.copy()  # where each stream starts: the last setpoint (resumed) or the measured joints
    for _ in range(200):
        target = q + rng.uniform(-0.12, 0.12, 6)
        s.set_target(target, q)
        prev, points = start.copy(), []
        while (sp := s.next()) is not None:
            assert np.max(np.abs(sp - prev)) <= max_step + 1e-12
            points.append(sp)
            prev = sp
        assert np.array_equal(points[-1], target)
        assert len(points) == int(np.ceil(np.max(np.abs(target - start)) / max_step - 1e-9))
        for p in points:  # on the segment start -> target
            t = np.dot(p - start, target - start) / np.dot(target - start, target - start)
            np.testing.assert_allclose(p, start + t * (target - start), atol=1e-12)
        q = target + rng.normal(0, 0.001, 6)  # the arm tracked it, within the resume tolerance
        start = target


def test_position_streamer_resumes_stops_and_restarts_from_the_measured_joints() -> None:
    from klsac_ros.safety import PositionStreamer

    s = PositionStreamer(100.0, 1.0, 1.0, resume_tolerance=0.05)  # 0.01 rad per setpoint
    q = np.zeros(6)
    s.set_target(np.full(6, 0.1), q)
    first = [s.next() for _ in range(3)]
    np.testing.assert_allclose(first[-1], np.full(6, 0.03))
    s.set_target(np.full(6, -0.1), np.full(6, 0.02))  # a new decision mid-stream: continue from 0.03
    np.testing.assert_allclose(s.next(), np.full(6, 0.02))
    s.stop()
    assert s.next() is None and not s.active
    s.set_target(np.full(6, 0.5), np.full(6, 0.3))  # the arm was jogged: start from where it is
    np.testing.assert_allclose(s.next(), np.full(6, 0.31))
    with pytest.raises(ValueError, match="rate"):
        PositionStreamer(0.0, 1.0)
    with pytest.raises(ValueError, match="velocity_limit"):
        PositionStreamer(100.0, -1.0)
    with pytest.raises(ValueError, match="target"):
        s.set_target(np.full(5, 0.0), np.zeros(6))
