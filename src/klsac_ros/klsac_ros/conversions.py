"""Message <-> array helpers of the policy node (pure: no running graph needed).

The hardware-side conversions (``/joint_states`` by name, poses, camera images) live in
:mod:`ur5_sim_bridge.conversions` and are shared with the simulator; this module adds what
only the policy side needs: reading the task inputs into arrays, and building the
commands it sends (UR controller topics and the documented
``klsac_interfaces/JointIncrement``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from numpy.typing import ArrayLike, NDArray
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from klsac_ros.state import gripper_from_tool_pose, point_in_pose, to_base_link
from ur5_sim_bridge.conversions import (
    JOINT_NAMES,
    float64_array,
    pose_array_positions,
    pose_position,
    sec_to_duration,
    stamp_to_ns,
)

__all__ = [
    "STATUS_FIELDS",
    "forward_command_msg",
    "joint_increment_msg",
    "marker_pose_to_gripper",
    "obstacles_from_msg",
    "position_from_pose_msg",
    "status_to_array",
    "tool_pose_to_gripper",
    "trajectory_msg",
]

#: Layout of a ``TaskStatus`` as cached by the policy node (see :func:`status_to_array`).
STATUS_FIELDS = ("terminated", "truncated", "step", "episode", "grasped")


def position_from_pose_msg(msg: Any) -> tuple[NDArray[np.float64], int]:
    """Position in base_link and stamp [ns] of a ``PoseStamped`` (frames ``base_link``/``base``).

    Raises:
        klsac_ros.state.FrameError: another frame.
    """
    return to_base_link(pose_position(msg), msg.header.frame_id), stamp_to_ns(msg.header.stamp)


def obstacles_from_msg(msg: Any, expected: int) -> tuple[NDArray[np.float64], int]:
    """Obstacle centres (``expected`` x 3, base_link) and stamp of a ``PoseArray``.

    Raises:
        ValueError: not exactly ``expected`` poses.
        klsac_ros.state.FrameError: unknown frame.
    """
    pts = pose_array_positions(msg)
    if pts.shape[0] != expected:
        raise ValueError(f"expected {expected} obstacle poses, got {pts.shape[0]}")
    return to_base_link(pts, msg.header.frame_id), stamp_to_ns(msg.header.stamp)


def tool_pose_to_gripper(msg: Any, tcp_offset: float) -> tuple[NDArray[np.float64], int]:
    """Gripper centre (base_link) and stamp from a ``/tcp_pose_broadcaster/pose`` message."""
    o = msg.pose.orientation
    g = gripper_from_tool_pose(pose_position(msg), (o.x, o.y, o.z, o.w), msg.header.frame_id, tcp_offset)
    return g, stamp_to_ns(msg.header.stamp)


def marker_pose_to_gripper(msg: Any, offset: Any) -> tuple[NDArray[np.float64], int]:
    """Gripper centre (base_link) and stamp from the pose of the gripper's marker
    (``object_localizer`` with its id): the point ``offset`` of the pose's frame."""
    o = msg.pose.orientation
    return point_in_pose(pose_position(msg), (o.x, o.y, o.z, o.w), msg.header.frame_id, offset), \
        stamp_to_ns(msg.header.stamp)


def status_to_array(msg: Any) -> NDArray[np.float64]:
    """``TaskStatus`` -> ``[terminated, truncated, step, episode, grasped]`` (floats)."""
    return np.array([float(msg.terminated), float(msg.truncated), float(msg.step), float(msg.episode),
                     float(msg.grasped)])


def trajectory_msg(
    target: ArrayLike, duration_s: float, stamp: Time | None = None, names: Sequence[str] = JOINT_NAMES
) -> JointTrajectory:
    """One-point ``JointTrajectory`` to absolute ``target`` reached after ``duration_s``.

    ``stamp`` None (zero) means "start now" for the joint trajectory controller.
    """
    msg = JointTrajectory()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.joint_names = list(names)
    point = JointTrajectoryPoint()
    point.positions = float64_array(target)
    point.time_from_start = sec_to_duration(duration_s)
    msg.points = [point]
    return msg


def forward_command_msg(target: ArrayLike) -> Float64MultiArray:
    """``Float64MultiArray`` for ``/forward_position_controller/commands`` (UR joint order)."""
    msg = Float64MultiArray()
    msg.data = float64_array(target)
    return msg


def joint_increment_msg(
    msg_type: Any,
    stamp: Time,
    observation: ArrayLike,
    action: ArrayLike,
    delta: ArrayLike,
    position: ArrayLike,
    sent: bool,
    blocked_reason: str,
    latency_ms: float,
    compute_ms: float = 0.0,
    names: Sequence[str] = JOINT_NAMES,
) -> Any:
    """Fill a ``klsac_interfaces/JointIncrement`` (class passed in, so this module needs no
    generated interfaces to be importable)."""
    msg = msg_type()
    msg.header.stamp = stamp
    msg.header.frame_id = "base_link"
    msg.name = list(names)
    msg.observation = float64_array(observation)
    msg.action = float64_array(action)
    msg.delta = float64_array(delta)
    msg.position = float64_array(position)
    msg.sent = bool(sent)
    msg.blocked_reason = blocked_reason
    msg.latency_ms = float(latency_ms)
    msg.compute_ms = float(compute_ms)
    return msg
