"""A client written only against the Universal Robots ROS 2 driver's documented topics.

Nothing of this project is imported here: just rclpy and the standard message packages,
exactly what a program written for the real UR5 would use. The contract test runs it
against ``ur5_sim_bridge sim_node``.
"""

from __future__ import annotations

import time

import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

UR_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


class URDriverClient(Node):
    """Reads /joint_states (by joint name) and commands through both controller topics."""

    def __init__(self) -> None:
        super().__init__("ur_driver_client")
        self.positions: dict[str, float] = {}
        self.joint_state_count = 0
        self.joint_state_names: list[str] = []
        self.tcp_pose: PoseStamped | None = None
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, 10)
        self.create_subscription(PoseStamped, "/tcp_pose_broadcaster/pose", self._on_tcp, 10)
        self.forward = self.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
        self.trajectory = self.create_publisher(
            JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", 10
        )

    def _on_joint_state(self, msg: JointState) -> None:
        self.joint_state_names = list(msg.name)
        self.positions = dict(zip(msg.name, msg.position))
        self.joint_state_count += 1

    def _on_tcp(self, msg: PoseStamped) -> None:
        self.tcp_pose = msg

    def joints(self) -> list[float]:
        """Current positions in the driver's documented joint order (looked up by name)."""
        return [self.positions[n] for n in UR_JOINTS]

    def send_forward(self, positions: list[float]) -> None:
        self.forward.publish(Float64MultiArray(data=[float(p) for p in positions]))

    def send_trajectory(self, names: list[str], positions: list[float], seconds: float) -> None:
        msg = JointTrajectory()
        msg.joint_names = list(names)
        point = JointTrajectoryPoint()
        point.positions = [float(p) for p in positions]
        point.time_from_start = Duration(sec=int(seconds), nanosec=int((seconds % 1) * 1e9))
        msg.points = [point]
        self.trajectory.publish(msg)

    def spin_until(self, cond, timeout: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                return bool(cond())
            rclpy.spin_once(self, timeout_sec=0.02)
        return True
