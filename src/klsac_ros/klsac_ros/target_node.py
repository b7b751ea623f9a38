"""``target_node``: the task's place targets on a cell, where no simulator publishes them.

policy_node needs ``/klsac/task/target_pose`` newer than its ``input_timeout``; on the real
cell nothing else publishes it. This node holds a list of place targets (``targets``: x, y,
z triples in ``frame_id``, e.g. measured with the robot's TCP on the target spots) and
publishes the current one every ``period`` seconds with a fresh stamp (the hold rule: a
static target never goes stale while the node runs, and goes stale within the watchdog
when it stops). The topic is also latched (transient local), so a late joiner gets it at
once.

=====================================  =====================================================
topic / service                        notes
=====================================  =====================================================
``/klsac/task/target_pose``            geometry_msgs/PoseStamped, out (``topic`` parameter)
``~/next``                             std_srvs/Trigger: the next target of the list (cycles)
=====================================  =====================================================
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from numpy.typing import NDArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from klsac_common.node_main import run_node
from klsac_common.params import ParamSpec, declare_parameters
from ur5_sim_bridge.conversions import pose_msg
from ur5_sim_bridge.ratelimit import RateLimiter

__all__ = ["TARGET_PARAMETERS", "TargetNode", "main", "parse_targets"]

TARGET_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("targets", [0.45, -0.15, 0.02], "place targets: x, y, z triples [m] in frame_id (cube centre at rest)"),
    ParamSpec("frame_id", "base_link", "frame of the targets (the policy's frame: base_link)"),
    ParamSpec("topic", "klsac/task/target_pose", "geometry_msgs/PoseStamped out"),
    ParamSpec("period", 0.1, "republish the current target this often, freshly stamped [s]", (0.01, 10.0)),
    ParamSpec("reach", 1.0, "refuse targets farther than this from the base [m] (UR5 reach 0.85)", (0.1, 5.0)),
)


def parse_targets(values: Sequence[float], reach: float = 1.0) -> NDArray[np.float64]:
    """``targets`` parameter -> (n, 3) array.

    Raises:
        ValueError: not a non-empty multiple of 3 finite numbers, or a target beyond ``reach``
            (the message names the parameter and the target).
    """
    arr = np.asarray(list(values), dtype=np.float64)
    if arr.size == 0 or arr.size % 3:
        raise ValueError(f"targets: expected x, y, z triples, got {arr.size} numbers")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"targets: contains NaN or inf: {arr.tolist()}")
    pts = arr.reshape(-1, 3)
    for i, p in enumerate(pts):
        if float(np.linalg.norm(p)) > reach:
            raise ValueError(f"targets[{i}] = {p.tolist()} is {np.linalg.norm(p):.3f} m from the base (reach {reach} m)")
    return pts


class TargetNode(Node):
    """Publishes the current place target (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__("target_node", **kwargs)  # type: ignore[arg-type]
        p = declare_parameters(self, TARGET_PARAMETERS)
        self.targets = parse_targets(p["targets"], float(p["reach"]))
        self.index = 0
        self._frame = str(p["frame_id"])
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self.create_publisher(PoseStamped, str(p["topic"]), qos)
        self._limit = RateLimiter(2.0, burst=2)
        self.create_service(Trigger, "~/next", self._on_next)
        self.create_timer(float(p["period"]), self._publish)
        self._publish()
        self.get_logger().info(f"target_node: {len(self.targets)} target(s) in {self._frame}, current "
                               f"{self.targets[0].tolist()}")

    def _publish(self) -> None:
        self._pub.publish(pose_msg(self.targets[self.index], self.get_clock().now().to_msg(), self._frame))

    def _on_next(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._limit.allow():
            response.success, response.message = False, "rate limited"
            return response
        self.index = (self.index + 1) % len(self.targets)
        self._publish()
        response.success = True
        response.message = f"target {self.index}: {self.targets[self.index].tolist()}"
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    """Console entry point ``target_node``."""
    run_node("target_node", TargetNode, args)

if __name__ == "__main__":
    main()
