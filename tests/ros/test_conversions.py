"""Message <-> array conversions of the sim bridge and the policy node (no ROS graph)."""

from __future__ import annotations

import array

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, PoseStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from klsac_common.geometry import quaternion_to_rotation, rotation_to_quaternion
from klsac_ros.conversions import (
    forward_command_msg,
    obstacles_from_msg,
    position_from_pose_msg,
    tool_pose_to_gripper,
    trajectory_msg,
)
from klsac_ros.state import FrameError
from ur5_sim_bridge.conversions import (
    JOINT_NAMES,
    CommandError,
    JointNameError,
    TrajectoryPoint,
    camera_info_msg,
    depth_image_msg,
    depth_mm_image_msg,
    duration_to_sec,
    forward_command_positions,
    interpolate_trajectory,
    joint_positions_by_name,
    joint_state_msg,
    matrix_to_pose,
    ns_to_time,
    pose_array_msg,
    pose_array_positions,
    pose_msg,
    rgb_image_msg,
    sec_to_duration,
    sec_to_time,
    stamp_to_ns,
    trajectory_points,
)
from ur5_sim_bridge.envs.kinematics import HOME_Q, fk_dh, gripper_centre

RNG = np.random.default_rng(7)


def _random_rotation() -> np.ndarray:
    q, r = np.linalg.qr(RNG.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_time_roundtrip_is_exact() -> None:
    for ns in (0, 1, 41_666_667, 1_000_000_000, 123_456_789_012):
        assert stamp_to_ns(ns_to_time(ns)) == ns
    assert stamp_to_ns(sec_to_time(1.5)) == 1_500_000_000
    assert duration_to_sec(sec_to_duration(0.25)) == pytest.approx(0.25)


@pytest.mark.parametrize("perm", [list(range(6)), [5, 4, 3, 2, 1, 0], [2, 0, 4, 1, 5, 3]])
def test_joint_positions_by_name_any_order(perm: list[int]) -> None:
    q = np.arange(6) * 0.1
    names = [JOINT_NAMES[i] for i in perm]
    out = joint_positions_by_name(names, [q[i] for i in perm])
    np.testing.assert_array_equal(out, q)


def test_joint_positions_by_name_extra_joint_allowed_or_rejected() -> None:
    names = [*JOINT_NAMES, "rg2_finger_joint"]
    pos = [0.0] * 7
    assert joint_positions_by_name(names, pos).shape == (6,)
    with pytest.raises(JointNameError, match="unknown"):
        joint_positions_by_name(names, pos, allow_extra=False)


@pytest.mark.parametrize(
    ("names", "positions", "match"),
    [
        (list(JOINT_NAMES[:5]), [0.0] * 5, "missing"),
        (["a", "b", "c", "d", "e", "f"], [0.0] * 6, "missing"),
        (list(JOINT_NAMES), [0.0] * 5, "positions"),
        ([*JOINT_NAMES[:5], JOINT_NAMES[0]], [0.0] * 6, "duplicate"),
    ],
)
def test_joint_positions_by_name_errors(names: list[str], positions: list[float], match: str) -> None:
    with pytest.raises(JointNameError, match=match):
        joint_positions_by_name(names, positions)


def test_joint_state_msg_uses_arrays_and_ur_names() -> None:
    msg = joint_state_msg(HOME_Q, ns_to_time(5))
    assert isinstance(msg, JointState)
    assert list(msg.name) == list(JOINT_NAMES)
    assert isinstance(msg.position, array.array)
    np.testing.assert_array_equal(np.asarray(msg.position), HOME_Q)
    with pytest.raises(ValueError):
        joint_state_msg([0.0] * 5, ns_to_time(0))


def test_forward_command_length_and_nan() -> None:
    np.testing.assert_array_equal(forward_command_positions([0.1] * 6), [0.1] * 6)
    for bad in ([0.0] * 5, [0.0] * 7, [], [0.0, 0.0, 0.0, 0.0, 0.0, float("nan")]):
        with pytest.raises(CommandError):
            forward_command_positions(bad)
    msg = forward_command_msg(HOME_Q)
    np.testing.assert_array_equal(forward_command_positions(msg.data), HOME_Q)


def _trajectory(names: list[str], points: list[tuple[float, list[float]]]) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = names
    for t, pos in points:
        p = JointTrajectoryPoint()
        p.positions = pos
        p.time_from_start = sec_to_duration(t)
        msg.points.append(p)
    return msg


def test_trajectory_points_reorders_by_name() -> None:
    names = list(reversed(JOINT_NAMES))
    msg = _trajectory(names, [(0.5, [6.0, 5.0, 4.0, 3.0, 2.0, 1.0]), (1.0, [0.0] * 6)])
    pts = trajectory_points(msg)
    np.testing.assert_array_equal(pts[0].positions, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert pts[1].time_from_start == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("names", "points", "match"),
    [
        ([*JOINT_NAMES[:5], "gripper"], [(1.0, [0.0] * 6)], "unknown"),
        (list(JOINT_NAMES[:5]), [(1.0, [0.0] * 5)], "misses"),
        (list(JOINT_NAMES), [], "no points"),
        (list(JOINT_NAMES), [(1.0, [0.0] * 5)], "positions"),
        (list(JOINT_NAMES), [(1.0, [float("nan")] * 6)], "NaN"),
        (list(JOINT_NAMES), [(1.0, [0.0] * 6), (0.5, [0.0] * 6)], "increase"),
    ],
)
def test_trajectory_points_errors(names: list[str], points: list[tuple[float, list[float]]], match: str) -> None:
    with pytest.raises(CommandError, match=match):
        trajectory_points(_trajectory(names, points))


def test_interpolate_trajectory() -> None:
    pts = [TrajectoryPoint(1.0, np.full(6, 1.0)), TrajectoryPoint(2.0, np.full(6, 3.0))]
    start = np.zeros(6)
    np.testing.assert_allclose(interpolate_trajectory(start, pts, 0.0), 0.0)
    np.testing.assert_allclose(interpolate_trajectory(start, pts, 0.5), 0.5)
    np.testing.assert_allclose(interpolate_trajectory(start, pts, 1.5), 2.0)
    np.testing.assert_allclose(interpolate_trajectory(start, pts, 9.0), 3.0)


def test_trajectory_msg_roundtrip() -> None:
    q = HOME_Q + 0.1
    msg = trajectory_msg(q, 0.04, ns_to_time(7))
    (pt,) = trajectory_points(msg)
    np.testing.assert_array_equal(pt.positions, q)
    assert pt.time_from_start == pytest.approx(0.04)
    assert stamp_to_ns(msg.header.stamp) == 7
    assert stamp_to_ns(trajectory_msg(q, 0.04).header.stamp) == 0  # "start now"


def test_quaternion_roundtrip() -> None:
    for _ in range(50):
        r = _random_rotation()
        q = rotation_to_quaternion(r)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quaternion_to_rotation(q), r, atol=1e-12)


def test_pose_messages_roundtrip_exactly() -> None:
    p = np.array([0.123456789, -0.5, 0.02])
    msg = pose_msg(p, ns_to_time(3), "base_link")
    pos, stamp = position_from_pose_msg(msg)
    np.testing.assert_array_equal(pos, p)
    assert stamp == 3
    pts = np.array([[0.4, 0.1, 0.035], [0.5, -0.02, 0.035]])
    arr = pose_array_msg(pts, ns_to_time(3), "base_link")
    assert isinstance(arr, PoseArray)
    np.testing.assert_array_equal(pose_array_positions(arr), pts)
    got, _ = obstacles_from_msg(arr, 2)
    np.testing.assert_array_equal(got, pts)
    with pytest.raises(ValueError):
        obstacles_from_msg(arr, 3)
    assert pose_array_positions(pose_array_msg(np.zeros((0, 3)), ns_to_time(0), "base_link")).shape == (0, 3)


def test_pose_in_base_frame_is_rotated_and_unknown_frames_rejected() -> None:
    msg = pose_msg([0.5, 0.1, 0.2], ns_to_time(0), "base")
    pos, _ = position_from_pose_msg(msg)
    np.testing.assert_allclose(pos, [-0.5, -0.1, 0.2])
    msg.header.frame_id = "camera_color_optical_frame"
    with pytest.raises(FrameError):
        position_from_pose_msg(msg)


def test_tcp_pose_gives_the_gripper_centre() -> None:
    """The sim's /tcp_pose_broadcaster/pose (tool0 in 'base') -> g equals the FK of theta."""
    for _ in range(10):
        q = HOME_Q + RNG.uniform(-0.5, 0.5, 6)
        msg = matrix_to_pose(fk_dh(q), ns_to_time(0), "base")
        assert isinstance(msg, PoseStamped)
        g, _ = tool_pose_to_gripper(msg, 0.168)
        np.testing.assert_allclose(g, gripper_centre(q), atol=1e-12)


def test_images_and_camera_info() -> None:
    rgb = RNG.integers(0, 255, (4, 5, 3), dtype=np.uint8)
    msg = rgb_image_msg(rgb, ns_to_time(1))
    assert (msg.encoding, msg.height, msg.width, msg.step) == ("rgb8", 4, 5, 15)
    assert msg.header.frame_id == "camera_color_optical_frame"
    np.testing.assert_array_equal(np.frombuffer(bytes(msg.data), np.uint8).reshape(4, 5, 3), rgb)
    depth = np.array([[0.5, np.nan], [-1.0, 70.0]])
    d = depth_image_msg(depth, ns_to_time(1))
    assert (d.encoding, d.step) == ("16UC1", 4)
    np.testing.assert_array_equal(np.frombuffer(bytes(d.data), "<u2").reshape(2, 2), [[500, 0], [0, 0]])
    mm = np.array([[1, 2], [3, 65535]], dtype=np.uint16)
    np.testing.assert_array_equal(
        np.frombuffer(bytes(depth_mm_image_msg(mm, ns_to_time(0)).data), "<u2").reshape(2, 2), mm
    )
    k = np.array([[617.0, 0, 319.5], [0, 617.0, 239.5], [0, 0, 1]])
    info = camera_info_msg(k, 640, 480, ns_to_time(1))
    np.testing.assert_array_equal(np.reshape(info.k, (3, 3)), k)
    assert (info.width, info.height, info.distortion_model) == (640, 480, "plumb_bob")
