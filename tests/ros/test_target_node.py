"""target_node: the place targets of a cell, republished fresh and latched (issue 15 #2)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_until

from klsac_ros.target_node import parse_targets


def test_parse_targets_validates_and_names_the_field() -> None:
    np.testing.assert_array_equal(parse_targets([0.4, 0.1, 0.02, 0.3, -0.2, 0.02]), [[0.4, 0.1, 0.02], [0.3, -0.2, 0.02]])
    for bad, match in (([], "triples"), ([0.1, 0.2], "triples"), ([0.1, float("nan"), 0.0], "NaN"),
                       ([2.0, 0.0, 0.0], r"targets\[0\]")):
        with pytest.raises(ValueError, match=match):
            parse_targets(bad)


@pytest.mark.ros
def test_target_is_fresh_latched_and_cycles(ros: Any, launch: Any) -> None:
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import Trigger

    sup = launch("real", [("target_node", "targets", [0.45, -0.15, 0.02, 0.35, 0.2, 0.02]),
                          ("target_node", "period", 0.1)], only=["target_node"])
    node = Node("target_listener")
    got: list[PoseStamped] = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(PoseStamped, "/klsac/task/target_pose", got.append, qos)
    try:
        assert spin_until(node, lambda: len(got) >= 5, 60.0), logs_of(sup)
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got[-5:]]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))  # freshly stamped: never stale
        assert abs(stamps[-1] - time.time()) < 2.0
        assert got[-1].header.frame_id == "base_link"
        np.testing.assert_allclose([got[-1].pose.position.x, got[-1].pose.position.y], [0.45, -0.15])
        client = node.create_client(Trigger, "/target_node/next")
        assert client.wait_for_service(10.0)
        fut = client.call_async(Trigger.Request())
        assert spin_until(node, fut.done, 10.0) and fut.result().success
        n = len(got)
        assert spin_until(node, lambda: len(got) > n + 1, 5.0)
        np.testing.assert_allclose([got[-1].pose.position.x, got[-1].pose.position.y], [0.35, 0.2])
    finally:
        node.destroy_node()
