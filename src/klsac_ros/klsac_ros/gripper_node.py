"""``gripper_node``: closes and opens the gripper through the UR driver's ``set_io`` service,
by the grasp / release rule of the simulator (:mod:`klsac_ros.gripper`).

On a real cell the gripper (an RG2 on the tool flange, or one behind the OnRobot URCap) is a
digital output of the robot; nothing else closes it. This node computes the gripper centre
from ``/joint_states`` with the project's forward kinematics
(``ur5_sim_bridge.envs.kinematics.gripper_centre``), compares it with the perceived cube and
the task target, and calls ``ur_msgs/srv/SetIO`` with ``gripper_io_fun`` / ``gripper_io_pin``
and ``gripper_close_state`` (or the open state: 0.0, or 1.0 when the close state is 0). The
same service of ``sim_node gripper_mode:=io`` drives the simulated gripper.

=============================================  ===============================================
topic / service                                notes
=============================================  ===============================================
``/joint_states``                              sensor_msgs/JointState in, joints by name
``/klsac/object_pose``                         geometry_msgs/PoseStamped in (perception), ``frame_id``
``/klsac/task/target_pose``                    geometry_msgs/PoseStamped in (target_node / sim)
``/io_and_status_controller/set_io``           ur_msgs/srv/SetIO, called
``.../robot_program_running`` (the driver's)   std_msgs/Bool in (latched): calls only while true
``/diagnostics``                               diagnostic_msgs/DiagnosticArray, every ``diagnostics_period``
=============================================  ===============================================

Parameters (``GRIPPER_PARAMETERS``, file ``src/klsac_ros/config/gripper_node.yaml``):

=========================  ==========================================================================
``env_config``             EnvConfig YAML ('' = defaults): ``grasp_radius``, ``success_tolerance``
``gripper_io_fun``         SetIO ``fun`` of the gripper output (1 FUN_SET_DIGITAL_OUT, 3 FUN_SET_ANALOG_OUT)
``gripper_io_pin``         SetIO ``pin`` (16 = PIN_TOOL_DOUT0, the tool connector's digital output 0)
``gripper_close_state``    SetIO ``state`` that closes the gripper (1.0)
``tcp_offset``             flange -> gripper centre along tool z [m] (NaN: the URDF's 0.168)
``input_timeout``          joint states older than this [s]: no decision
``object_hold``            decide on a cube pose up to this old [s]
``target_timeout``         open only on a target up to this old [s]
``slip_distance``          a cube seen this far from the grip after the close: grasp lost [m]
``stamp_tolerance``        slip check against the joint state within this of the pose's stamp [s]
``call_rate``              SetIO calls per second at most; ``call_timeout``, ``retry_period`` [s]
``open_on_start``          command open once at start (the gripper's state is then known)
``dry_run``                decide and log, call nothing
``*_topic``, ``set_io_service``, ``frame_id``, ``diagnostics_period``, ``log_throttle``
=========================  ==========================================================================

Input ages are measured on the node's monotonic clock from the moment a message arrived, so
the node works with the driver's wall-clock stamps and the simulator's sim-time stamps
alike. A malformed message (missing joints, non-finite values, another frame) is logged
(throttled), counted and dropped; the node keeps running. A failed call (``success:
false``, no answer within ``call_timeout``, no service) is retried every
``retry_period`` while the decision stands. While the robot program does not run (the
pendant's stop, a protective stop, the program not yet started) no call goes out: the rule
keeps deciding from the inputs, and the gripper is brought to its decision once the program
runs again (counted as ``held_calls`` in ``/diagnostics``); ``require_program_running:
false`` turns the gate off (bag replays, a bench without the driver).
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from numpy.typing import NDArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from klsac_common.node_main import run_node
from klsac_common.params import ParamSpec, declare_parameters
from klsac_ros.gripper import GripperConfig, GripperRule
from klsac_ros.params import GRIPPER_IO_PARAMETERS, PROGRAM_RUNNING_PARAMETERS
from ur5_sim_bridge.conversions import (
    diagnostics_msg,
    joint_positions_by_name,
    pose_position,
    stamp_to_ns,
)
from ur5_sim_bridge.envs.config import EnvConfig, load_env_config
from ur5_sim_bridge.envs.kinematics import TCP_OFFSET, gripper_centre
from ur5_sim_bridge.ratelimit import RateLimiter
from ur5_sim_bridge.ur_io import GripperIO, output_name
from ur_msgs.srv import SetIO

__all__ = ["GRIPPER_PARAMETERS", "GripperNode", "main"]

GRIPPER_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("env_config", "", "ur5_sim_bridge EnvConfig YAML ('' = defaults): grasp_radius, success_tolerance"),
    *GRIPPER_IO_PARAMETERS,
    ParamSpec("tcp_offset", math.nan, "flange -> gripper centre along tool z [m] (NaN: URDF)"),
    ParamSpec("input_timeout", 0.5, "joint states older than this [s]: no decision", (0.001, 3600.0)),
    ParamSpec("object_hold", 10.0, "decide on a perceived cube pose up to this old [s]", (0.001, 3600.0)),
    ParamSpec("target_timeout", 1.0, "open only on a target pose up to this old [s]", (0.001, 3600.0)),
    ParamSpec("slip_distance", 0.05, "a cube perceived after the close this far from the grip: grasp lost [m]",
              (0.001, 1.0)),
    ParamSpec("stamp_tolerance", 0.05, "slip check: the joint state nearest the cube pose's stamp must be this "
              "close to it [s] (else no check)", (0.0, 10.0)),
    ParamSpec("call_rate", 5.0, "SetIO calls per second at most (burst 2)", (0.1, 100.0)),
    ParamSpec("call_timeout", 2.0, "a SetIO call unanswered this long has failed [s]", (0.01, 60.0)),
    ParamSpec("retry_period", 0.5, "wait this long after a failed call before retrying [s]", (0.01, 60.0)),
    ParamSpec("open_on_start", True, "command the gripper open once at start"),
    ParamSpec("dry_run", False, "decide and log, call nothing"),
    *PROGRAM_RUNNING_PARAMETERS,
    ParamSpec("joint_states_topic", "joint_states", "sensor_msgs/JointState input"),
    ParamSpec("object_pose_topic", "klsac/object_pose", "perceived cube pose (geometry_msgs/PoseStamped)"),
    ParamSpec("target_topic", "klsac/task/target_pose", "task target (geometry_msgs/PoseStamped)"),
    ParamSpec("set_io_service", "io_and_status_controller/set_io", "ur_msgs/srv/SetIO of the UR driver"),
    ParamSpec("frame_id", "base_link", "frame of the object and target poses"),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", (0.05, 60.0)),
    ParamSpec("log_throttle", 5.0, "repeat a warning at most this often [s]", (0.0, 3600.0)),
)

#: How often pending calls are checked for timeouts and retried [s].
_TICK = 0.05
#: Joint states kept for the slip check (2 s of the UR driver's 500 Hz).
_HISTORY = 1000


class GripperNode(Node):
    """Calls set_io by the grasp / release rule (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("gripper_node", **kwargs)
        p = declare_parameters(self, GRIPPER_PARAMETERS)
        env = load_env_config(p["env_config"]) if p["env_config"] else EnvConfig()
        tcp = TCP_OFFSET if math.isnan(float(p["tcp_offset"])) else float(p["tcp_offset"])
        self.cfg = GripperConfig.from_env(
            env, io=GripperIO(int(p["gripper_io_fun"]), int(p["gripper_io_pin"]), float(p["gripper_close_state"])),
            tcp_offset=tcp, input_timeout=float(p["input_timeout"]), object_hold=float(p["object_hold"]),
            target_timeout=float(p["target_timeout"]), slip_distance=float(p["slip_distance"]),
            call_rate=float(p["call_rate"]), call_timeout=float(p["call_timeout"]),
            retry_period=float(p["retry_period"]), open_on_start=bool(p["open_on_start"]),
            dry_run=bool(p["dry_run"]), frame_id=str(p["frame_id"]),
        )
        self.rule = GripperRule(self.cfg)
        self._throttle = float(p["log_throttle"])
        self._limit = RateLimiter(self.cfg.call_rate, burst=2)
        # newest inputs and their arrival times (monotonic s)
        self._g: NDArray[np.float64] | None = None
        self._b: NDArray[np.float64] | None = None
        self._y: NDArray[np.float64] | None = None
        self._t_g = self._t_b = self._t_y = -math.inf
        self._t_change = -math.inf  # when rule.closed last changed
        self._t_ack = -math.inf  # when the last call was acknowledged
        self._b_stamp = 0  # header stamp of the newest cube pose [ns]
        #: (stamp [ns], gripper centre) of the recent joint states, for the slip check
        self._history: deque[tuple[int, NDArray[np.float64]]] = deque(maxlen=_HISTORY)
        self._stamp_tolerance_ns = int(float(p["stamp_tolerance"]) * 1e9)
        #: the state the gripper is known to be in (None: unknown); a call goes out while it
        #: differs from the rule's
        self.acknowledged: bool | None = None if self.cfg.open_on_start else False
        self._pending: tuple[bool, float, Any] | None = None  # (close, sent at, future)
        self._last_failure = -math.inf
        self.calls_ok = 0
        self.call_failures = 0
        self.decisions = 0
        self.dropped: Counter[str] = Counter()
        #: the driver's robot_program_running (None: no message yet); with
        #: require_program_running no call goes out unless it is True
        self.program_running: bool | None = None
        self._require_running = bool(p["require_program_running"])
        self.held_calls = 0  # calls the program state held back

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(JointState, str(p["joint_states_topic"]), self._on_joint_states, reliable)
        self.create_subscription(PoseStamped, str(p["object_pose_topic"]), self._on_object, reliable)
        self.create_subscription(PoseStamped, str(p["target_topic"]), self._on_target, reliable)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Bool, str(p["program_running_topic"]), self._on_program_running, latched)
        self._client = self.create_client(SetIO, str(p["set_io_service"]))
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # timers on the steady clock: retries and timeouts go on while sim time stands still
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics, clock=steady)
        self.create_timer(_TICK, self._on_tick, clock=steady)
        io = self.cfg.io
        self.get_logger().info(
            f"gripper_node: {output_name(io.fun, io.pin)} (fun {io.fun}, pin {io.pin}) = {io.close_state:g} closes, "
            f"{io.open_state:g} opens; grasp_radius {self.cfg.grasp_radius * 1e3:g} mm, success_tolerance "
            f"{self.cfg.success_tolerance * 1e3:g} mm" + ("; DRY RUN: no calls" if self.cfg.dry_run else "")
        )

    # -- inputs ----------------------------------------------------------------------------
    def _drop(self, what: str, err: object) -> None:
        self.dropped[what] += 1
        self.get_logger().warning(f"{what} dropped: {err}", throttle_duration_sec=self._throttle)

    def _pose(self, msg: PoseStamped, what: str) -> NDArray[np.float64] | None:
        try:
            if msg.header.frame_id != self.cfg.frame_id:
                raise ValueError(f"frame {msg.header.frame_id!r}, expected {self.cfg.frame_id!r}")
            pos = pose_position(msg)
            if not np.all(np.isfinite(pos)):
                raise ValueError(f"non-finite position {pos.tolist()}")
        except Exception as err:  # noqa: BLE001 - malformed input must not stop the node
            self._drop(what, err)
            return None
        return pos

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            q = joint_positions_by_name(msg.name, msg.position)
            if not np.all(np.isfinite(q)):
                raise ValueError(f"non-finite joint positions {q.tolist()}")
            g = gripper_centre(q, self.cfg.tcp_offset)
        except Exception as err:  # noqa: BLE001
            self._drop("joint_states", err)
            return
        self._g, self._t_g = g, time.monotonic()
        self._history.append((stamp_to_ns(msg.header.stamp), g))
        self._evaluate()

    def _on_program_running(self, msg: Bool) -> None:
        running = bool(msg.data)
        if running != self.program_running:
            self.get_logger().warning(f"robot program {'running: set_io calls allowed' if running else 'stopped: no set_io calls'}")
        self.program_running = running
        self._send()

    def _on_object(self, msg: PoseStamped) -> None:
        pos = self._pose(msg, "object_pose")
        if pos is not None:
            self._b, self._t_b, self._b_stamp = pos, time.monotonic(), stamp_to_ns(msg.header.stamp)

    def _on_target(self, msg: PoseStamped) -> None:
        pos = self._pose(msg, "target_pose")
        if pos is not None:
            self._y, self._t_y = pos, time.monotonic()

    # -- decision --------------------------------------------------------------------------
    def _evaluate(self) -> None:
        now = time.monotonic()
        cfg = self.cfg
        if self._g is None or now - self._t_g > cfg.input_timeout:
            return
        b = self._b if now - self._t_b <= cfg.object_hold else None
        y = self._y if now - self._t_y <= cfg.target_timeout else None
        # the slip check needs a gripper known to be closed when the cube was seen
        closed_then = self.acknowledged is True and self._t_b > self._t_ack
        g_at_b = self._gripper_at(self._b_stamp) if closed_then else None
        reason = self.rule.update(self._g, b, self._t_b > self._t_change, y, g_at_b)
        if reason is not None:
            self._t_change = now
            self.decisions += 1
            self.get_logger().info(reason)
        self._send()

    def _gripper_at(self, stamp_ns: int) -> NDArray[np.float64] | None:
        """The gripper centre of the joint state stamped nearest ``stamp_ns`` (within
        ``stamp_tolerance``), or None."""
        if stamp_ns <= 0 or not self._history:
            return None
        t, g = min(self._history, key=lambda e: abs(e[0] - stamp_ns))
        return g if abs(t - stamp_ns) <= self._stamp_tolerance_ns else None

    def _send(self) -> None:
        """Call set_io when the gripper is not known to be where the rule wants it."""
        want = self.rule.closed
        now = time.monotonic()
        if self.acknowledged is want or self._pending is not None:
            return
        if self._require_running and self.program_running is not True:
            # as policy_node's commands: nothing moves while the robot program does not run
            self.held_calls += 1
            self.get_logger().warning(f"{'close' if want else 'open'} held: robot program "
                                      f"{'stopped' if self.program_running is False else 'state not received yet'}",
                                      throttle_duration_sec=self._throttle)
            return
        if now - self._last_failure < self.cfg.retry_period or not self._limit.allow():
            return
        io = self.cfg.io
        state = io.state_for(want)
        if self.cfg.dry_run:
            self.get_logger().info(f"dry run: would call set_io fun {io.fun} pin {io.pin} state {state:g} "
                                   f"({'close' if want else 'open'})")
            self.acknowledged = want
            return
        if not self._client.service_is_ready():
            self._failed(want, "set_io service not available")
            return
        request = SetIO.Request(fun=io.fun, pin=io.pin, state=state)
        future = self._client.call_async(request)
        self._pending = (want, now, future)
        future.add_done_callback(self._on_response)

    def _on_response(self, future: Any) -> None:
        if self._pending is None or self._pending[2] is not future:
            return  # timed out before: already counted as a failure
        want = self._pending[0]
        self._pending = None
        try:
            ok = bool(future.result().success)
        except Exception as err:  # noqa: BLE001
            self._failed(want, f"call raised {err!r}")
            return
        if not ok:
            self._failed(want, "set_io answered success: false")
            return
        self.acknowledged, self._t_ack = want, time.monotonic()
        self.calls_ok += 1
        self.get_logger().info(f"gripper {'closed' if want else 'opened'} (set_io fun {self.cfg.io.fun} pin "
                               f"{self.cfg.io.pin} state {self.cfg.io.state_for(want):g})")
        self._send()  # the rule may have changed its mind meanwhile

    def _failed(self, want: bool, why: str) -> None:
        self.call_failures += 1
        self._last_failure = time.monotonic()
        self.get_logger().warning(f"{'close' if want else 'open'} failed: {why}; retrying every "
                                  f"{self.cfg.retry_period:g} s", throttle_duration_sec=self._throttle)

    def _on_tick(self) -> None:
        if self._pending is not None and time.monotonic() - self._pending[1] > self.cfg.call_timeout:
            want, _, future = self._pending
            self._pending = None
            self._client.remove_pending_request(future)
            self._failed(want, f"no answer within {self.cfg.call_timeout:g} s")
        self._send()

    # -- diagnostics -----------------------------------------------------------------------
    def diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        """``(level, message, values)`` of ``/diagnostics``."""
        now = time.monotonic()

        def age(t: float) -> float:
            return now - t if math.isfinite(t) else -1.0

        values: dict[str, Any] = {
            "commanded": "closed" if self.rule.closed else "open",
            "acknowledged": {None: "unknown", True: "closed", False: "open"}[self.acknowledged],
            "armed": self.rule.armed, "call_pending": self._pending is not None, "calls_ok": self.calls_ok,
            "call_failures": self.call_failures, "decisions": self.decisions, "dry_run": self.cfg.dry_run,
            "program_running": self.program_running, "held_calls": self.held_calls,
            "joint_states_age_s": age(self._t_g), "object_age_s": age(self._t_b), "target_age_s": age(self._t_y),
            **{f"dropped_{k}": v for k, v in sorted(self.dropped.items())},
        }
        if self._g is None or now - self._t_g > self.cfg.input_timeout:
            return 1, "no recent joint states: no decisions", values
        if self.acknowledged is not self.rule.closed and now - self._last_failure < 5.0:
            return 2, "set_io calls failing", values
        if self._require_running and self.program_running is not True:
            return 1, "robot program not running: no set_io calls", values
        return 0, "dry run" if self.cfg.dry_run else "ok", values

    def _publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics()
        self._diag_pub.publish(diagnostics_msg(DiagnosticArray, DiagnosticStatus, KeyValue, "gripper_node: gripper",
                                               "ur5_gripper", values, level, message, self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Console entry point ``gripper_node``."""
    run_node("gripper_node", GripperNode, args)

if __name__ == "__main__":
    main()
