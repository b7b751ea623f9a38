"""Test helper process: publish a known, index-derived message sequence.

Usage: python known_publisher.py COUNT RATE_HZ [--late-after S] [--wait-sub S] [--best-effort]

Topics: /joint_states (JointState), /forward_position_controller/commands
(Float64MultiArray), /klsac/object_pose (PoseStamped, created ``--late-after`` s later).
Message i carries i in every field, so a reader can check content and order. Before
publishing on a topic it waits (up to ``--wait-sub`` s) for a subscriber, so a recorder
that has discovered the topic gets every message. Prints one JSON line per topic with
the send times.
"""

from __future__ import annotations

import argparse
import json
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

JOINTS = [
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
    "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
]


def joint_state(i: int) -> JointState:
    msg = JointState()
    msg.header.stamp.sec = i
    msg.header.frame_id = "base"
    msg.name = JOINTS
    msg.position = [i * 0.01 + j for j in range(6)]
    msg.velocity = [float(i)] * 6
    return msg


def command(i: int) -> Float64MultiArray:
    return Float64MultiArray(data=[float(i) + 0.5 * j for j in range(6)])


def pose(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.header.stamp.nanosec = i
    msg.pose.position.x = float(i)
    msg.pose.position.y = -float(i)
    msg.pose.orientation.w = 1.0
    return msg


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("count", type=int)
    parser.add_argument("rate", type=float)
    parser.add_argument("--late-after", type=float, default=1.0)
    parser.add_argument("--wait-sub", type=float, default=20.0)
    parser.add_argument("--best-effort", action="store_true")
    parser.add_argument("--linger", type=float, default=0.5)
    args = parser.parse_args()
    rclpy.init()
    node = Node("known_publisher")
    qos = QoSProfile(depth=100)
    if args.best_effort:
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    pubs = {
        "/joint_states": (node.create_publisher(JointState, "/joint_states", qos), joint_state),
        "/forward_position_controller/commands": (
            node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", qos),
            command,
        ),
    }
    time.sleep(args.late_after)
    pubs["/klsac/object_pose"] = (node.create_publisher(PoseStamped, "/klsac/object_pose", qos), pose)
    deadline = time.monotonic() + args.wait_sub
    while time.monotonic() < deadline and not all(
        p.get_subscription_count() > 0 for p, _ in pubs.values()
    ):
        time.sleep(0.05)
    time.sleep(0.3)  # let the subscriptions' readers match fully
    sent: dict[str, list[int]] = {name: [] for name in pubs}
    period = 1.0 / args.rate
    start = time.monotonic()
    for i in range(args.count):
        target = start + i * period
        while time.monotonic() < target:
            time.sleep(max(0.0, min(0.01, target - time.monotonic())))
        for name, (pub, make) in pubs.items():
            pub.publish(make(i))
            sent[name].append(time.time_ns())
    time.sleep(args.linger)
    for name, stamps in sent.items():
        print(json.dumps({"topic": name, "count": len(stamps), "first": stamps[0], "last": stamps[-1]}))
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
