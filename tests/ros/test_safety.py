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
