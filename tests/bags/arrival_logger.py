"""Test helper process: log when messages of one Float64MultiArray topic (and /clock) arrive
(middleware receive time).

Usage: python arrival_logger.py TOPIC COUNT TIMEOUT_S [--clock]
Prints READY once subscribed, then at the end one JSON line:
{"arrivals": [[wall_ns, data[0]], ...], "clock": [[wall_ns, clock_ns], ...]}.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("topic")
    parser.add_argument("count", type=int)
    parser.add_argument("timeout", type=float)
    parser.add_argument("--clock", action="store_true")
    args = parser.parse_args()
    rclpy.init()
    node = Node("arrival_logger")
    arrivals: list[list[float]] = []
    clock: list[list[int]] = []
    def on_data(m: Any, info: Any) -> None:
        arrivals.append([info["received_timestamp"], m.data[0]])

    def on_clock(m: Any, info: Any) -> None:
        clock.append([info["received_timestamp"], m.clock.sec * 10**9 + m.clock.nanosec])

    data_cb: Any = on_data  # rclpy accepts (msg, message info) callbacks
    clock_cb: Any = on_clock
    node.create_subscription(Float64MultiArray, args.topic, data_cb, QoSProfile(depth=1000))
    if args.clock:
        node.create_subscription(
            Clock, "/clock", clock_cb, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
    print("READY", flush=True)
    deadline = time.monotonic() + args.timeout
    while len(arrivals) < args.count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({"arrivals": arrivals, "clock": clock}), flush=True)
    # The result is out. Skip the DDS teardown: under load destroy_node()/shutdown()
    # occasionally blocks for minutes (seen once in `make test`: output complete, exit hung).
    os._exit(0)


if __name__ == "__main__":
    main()
