"""The gripper on I/O (issue 15 #1): ur_msgs, sim_node's set_io, gripper_node.

* ``src/ur_msgs`` is wire-compatible with upstream's 2.6.0 (its type hashes);
* the SetIO model (:mod:`ur5_sim_bridge.ur_io`) and the grasp rule (:mod:`klsac_ros.gripper`)
  without a graph;
* a client of the documented ``/io_and_status_controller/set_io`` service closes and opens
  the simulated gripper (``gripper_mode io``) and is refused on bad requests;
* ``gripper_node`` + ``sim_node`` (profile ``sim_io``): driving the arm to the cube ends with
  the cube grasped through set_io, and to the target with it released there.

``gripper_mode auto`` (the default) is unchanged bit for bit: the determinism test
``tests/sim/test_env.py::test_same_seed_same_trajectory_regardless_of_history`` and the
grasp tests of ``tests/sim/test_grasp.py`` run it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_until

from klsac_ros.gripper import GripperConfig, GripperRule
from ur5_sim_bridge.envs.config import EnvConfig
from ur5_sim_bridge.envs.kinematics import HOME_Q, JOINT_NAMES, fk_tcp, ik_tcp
from ur5_sim_bridge.ur_io import GripperIO, IOBank, IORequestError, check_request

ROOT = Path(__file__).resolve().parents[2]

#: RIHS01 type hashes (what DDS matches on Jazzy) that ros-industrial/ur_msgs 2.6.0 (the
#: ros-jazzy-ur-msgs release) generates; src/ur_msgs must generate the same (README.md)
TYPE_HASHES = {
    "srv/SetIO": "RIHS01_5cb0c89ea4479b2947fccdac0f92dd6636c4b7fc3a312f79ec7fb68a1daa6cd5",
    "msg/IOStates": "RIHS01_7a62606d52c4b2aaa3fd3c5bc565cfda9c6fe8c2d69bbc7e3eadccde4cfc2a32",
}


# ---------------------------------------------------------------------------- no graph
@pytest.mark.parametrize(("fun", "pin", "state", "match"), [
    (2, 0, 1.0, "FUN_SET_FLAG"), (0, 0, 1.0, "unknown fun"), (9, 16, 1.0, "unknown fun"),
    (1, 18, 1.0, "pin 18"), (1, -1, 1.0, "pin -1"), (3, 2, 0.5, "pin 2"), (3, 0, 2.0, r"outside \[0, 1\]"),
    (4, 0, 5.0, "5 V"), (1, 16, math.nan, "not finite"),
])
def test_set_io_model_refuses_what_the_driver_refuses(fun: int, pin: int, state: float, match: str) -> None:
    with pytest.raises(IORequestError, match=match):
        check_request(fun, pin, state)


def test_set_io_model_sets_outputs_and_maps_the_gripper() -> None:
    bank = IOBank()
    bank.apply(1, 16, 1.0)
    bank.apply(1, 3, 0.2)  # any non-zero state is high, as the driver casts it
    bank.apply(3, 1, 0.25)
    bank.apply(4, 0, 24.0)
    assert bank.digital_out[16] and bank.digital_out[3] and not bank.digital_out[17]
    assert bank.analog_out == [0.0, 0.25] and bank.tool_voltage == 24
    with pytest.raises(IORequestError):
        bank.apply(1, 17, math.inf)
    assert not bank.digital_out[17]  # a refused request changes nothing
    gio = GripperIO()
    assert (gio.fun, gio.pin, gio.close_state, gio.open_state) == (1, 16, 1.0, 0.0)
    assert gio.decode(1, 16, 1.0) is True and gio.decode(1, 16, 0.0) is False and gio.decode(1, 17, 1.0) is None
    inverted = GripperIO(close_state=0.0)
    assert inverted.open_state == 1.0 and inverted.decode(1, 16, 0.0) is True
    for kwargs, field in (({"fun": 4}, "gripper_io_fun"), ({"pin": 18}, "gripper_io_pin"),
                          ({"fun": 3, "pin": 0, "close_state": 5.0}, "gripper_close_state")):
        with pytest.raises(ValueError, match=field):
            GripperIO(**kwargs)  # type: ignore[arg-type]


def test_gripper_config_reads_the_env_thresholds_and_validates() -> None:
    env = EnvConfig().replace(grasp_radius=0.015, success_tolerance=0.025)
    cfg = GripperConfig.from_env(env)
    assert (cfg.grasp_radius, cfg.success_tolerance) == (0.015, 0.025)
    assert (GripperConfig().grasp_radius, GripperConfig().success_tolerance) == (0.02, 0.03) == (
        EnvConfig().grasp_radius, EnvConfig().success_tolerance)
    for field, value in (("call_rate", 0.0), ("input_timeout", math.nan), ("slip_distance", 0.01),
                         ("tcp_offset", math.inf), ("frame_id", "")):
        with pytest.raises(ValueError, match=field):
            GripperConfig(**{field: value})  # type: ignore[arg-type]


def test_gripper_rule_is_the_envs_grasp_and_release_rule() -> None:
    rule = GripperRule(GripperConfig())
    b, y = np.array([0.45, 0.1, 0.02]), np.array([0.45, -0.1, 0.02])
    assert rule.update(b + [0, 0, 0.021], b, True, y) is None and not rule.closed  # just outside grasp_radius
    assert rule.update(b + [0, 0, 0.019], b, True, y) is not None and rule.closed
    carried = y + [0, 0, 0.05]  # held 5 cm above the target: not yet within success_tolerance
    assert rule.update(carried + [0, 0, 0.019], None, False, y) is None and rule.closed
    np.testing.assert_allclose(rule.held_object(carried + [0, 0, 0.019]), carried)
    assert "target" in str(rule.update(y + [0, 0, 0.045], None, False, y)) and not rule.closed  # 2.6 cm
    # released at the target: no new grasp there, whatever the (old or new) cube poses say
    assert rule.update(y + [0, 0, 0.019], b, False, y) is None and not rule.armed  # pose from before
    assert rule.update(y + [0, 0, 0.019], y, True, y) is None and not rule.closed
    # a new cube away from the target re-arms the rule once the gripper is clear of it
    b2 = np.array([0.5, 0.2, 0.02])
    assert rule.update(y + [0, 0, 0.06], b2, True, y) is None and rule.armed
    assert rule.update(b2 + [0, 0, 0.01], b2, True, y) is not None and rule.closed
    # a cube seen after the close far from where the grip was at that time: the grasp was lost
    lifted = b2 + [0, 0, 0.2]
    assert rule.update(lifted, b2, True, y) is None and rule.closed  # the pose's time unknown: no check
    assert rule.update(lifted, b2, True, y, g_at_b=b2 + [0, 0, 0.01]) is None  # seen in the grip then
    assert "lost" in str(rule.update(lifted, b2, True, y, g_at_b=lifted)) and not rule.closed and not rule.armed
    assert rule.update(b2 + [0, 0, 0.2], b2, True, y) is None and rule.armed


# ---------------------------------------------------------------------------- graph
class Cell:
    """What a program on the cell sees of the simulated UR5: joint states, the ground-truth
    cube, the task status, the driver's IOStates; forward commands and set_io calls."""

    def __init__(self) -> None:
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from klsac_interfaces.msg import TaskStatus
        from ur5_sim_bridge.conversions import record_qos
        from ur_msgs.msg import IOStates
        from ur_msgs.srv import SetIO

        self.node = Node("gripper_test_cell")
        self.status: list[Any] = []
        self.io: list[Any] = []
        self.q: np.ndarray | None = None
        self.cube: np.ndarray | None = None
        self.node.create_subscription(TaskStatus, "/klsac/task/status", self.status.append, record_qos())
        self.node.create_subscription(IOStates, "/io_and_status_controller/io_states", self.io.append, 10)
        self.node.create_subscription(JointState, "/joint_states", self._on_js, 10)
        self.node.create_subscription(PoseStamped, "/klsac/sim/object_pose", self._on_cube, 10)
        self.forward = self.node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
        self.set_io = self.node.create_client(SetIO, "/io_and_status_controller/set_io")

    def _on_js(self, msg: Any) -> None:
        index = {n: i for i, n in enumerate(msg.name)}
        if all(n in index for n in JOINT_NAMES):  # (the test's own malformed message is not)
            self.q = np.array([msg.position[index[n]] for n in JOINT_NAMES])

    def _on_cube(self, msg: Any) -> None:
        if msg.header.frame_id != "base_link":  # the test's own malformed message
            return
        p = msg.pose.position
        self.cube = np.array([p.x, p.y, p.z])

    def wait(self, cond: Any, timeout: float = 10.0) -> bool:
        return spin_until(self.node, cond, timeout)

    def call(self, fun: int, pin: int, state: float) -> bool:
        from ur_msgs.srv import SetIO

        fut = self.set_io.call_async(SetIO.Request(fun=fun, pin=pin, state=float(state)))
        assert self.wait(fut.done), "set_io did not answer"
        return bool(fut.result().success)

    def move_to(self, tcp: Any, max_steps: int = 8, until: Any = None) -> None:
        """Drive the gripper centre to ``tcp`` (tool down), one lock-step command at a time."""
        from std_msgs.msg import Float64MultiArray

        assert self.q is not None
        goal, _ = ik_tcp(np.asarray(tcp, dtype=float), fk_tcp(HOME_Q)[:3, :3], self.q)
        for _ in range(max_steps):
            if np.max(np.abs(self.q - goal)) < 2e-3 or (until is not None and until()):
                return
            n = self.status[-1].step
            self.forward.publish(Float64MultiArray(data=[float(v) for v in goal]))
            assert self.wait(lambda n=n: self.status[-1].step > n), "no step"
        assert np.max(np.abs(self.q - goal)) < 2e-3 or (until is not None and until()), (self.q, goal)


@pytest.fixture
def cell(ros: Any) -> Any:
    c = Cell()
    yield c
    c.node.destroy_node()


SIM_OVERRIDES = [("sim_node", "lockstep", True), ("sim_node", "publish_camera", False),
                 ("sim_node", "publish_clock", False), ("sim_node", "log_throttle", 0.0)]


@pytest.mark.ros
def test_ur_msgs_type_hashes(workspace: Path) -> None:
    for name, digest in TYPE_HASHES.items():
        desc = json.loads((workspace / "ur_msgs" / "share" / "ur_msgs" / f"{name}.json").read_text())
        assert desc["type_hashes"][0]["hash_string"] == digest, name


@pytest.mark.ros
def test_set_io_client_closes_and_opens_the_simulated_gripper(launch: Any, cell: Cell) -> None:
    from ur_msgs.srv import SetIO

    sup = launch("sim_io", SIM_OVERRIDES, only=["sim_node"])
    assert cell.wait(lambda: cell.set_io.service_is_ready() and cell.status and cell.q is not None
                     and cell.cube is not None and cell.io, 60.0), logs_of(sup)
    req = SetIO.Request
    # (b) what the driver refuses is refused, and the node keeps serving
    for fun, pin, state in ((req.FUN_SET_FLAG, 0, 1.0), (7, 0, 1.0), (req.FUN_SET_DIGITAL_OUT, 18, 1.0),
                            (req.FUN_SET_DIGITAL_OUT, -3, 1.0), (req.FUN_SET_ANALOG_OUT, 2, 0.5),
                            (req.FUN_SET_TOOL_VOLTAGE, 0, 5.0), (req.FUN_SET_DIGITAL_OUT, req.PIN_TOOL_DOUT0, math.nan)):
        assert not cell.call(fun, pin, state), (fun, pin, state)
    assert cell.call(req.FUN_SET_DIGITAL_OUT, req.PIN_DOUT3, req.STATE_ON)  # another output: set, no gripper
    assert cell.wait(lambda: cell.io[-1].digital_out_states[3].state)
    assert len(cell.io[-1].digital_out_states) == 18 and not cell.io[-1].digital_out_states[16].state
    # (a) at the cube: the tool output closes the gripper on it, the cube is lifted, opening drops it
    cube = cell.cube.copy()
    cell.move_to(cube + [0.0, 0.0, 0.06])
    cell.move_to(cube)
    assert not cell.status[-1].grasped  # within grasp_radius, yet nothing closes by itself
    assert cell.call(req.FUN_SET_DIGITAL_OUT, req.PIN_TOOL_DOUT0, req.STATE_ON)
    assert cell.wait(lambda: cell.status[-1].grasped), logs_of(sup)
    assert cell.wait(lambda: cell.io[-1].digital_out_states[16].state)
    cell.move_to(cube + [0.0, 0.0, 0.05])
    assert cell.status[-1].grasped and cell.wait(lambda: cell.cube[2] > cube[2] + 0.04)
    assert cell.call(req.FUN_SET_DIGITAL_OUT, req.PIN_TOOL_DOUT0, req.STATE_OFF)
    assert cell.wait(lambda: not cell.status[-1].grasped and not cell.io[-1].digital_out_states[16].state)
    assert sup.exited() == []
    log = (sup.log_dir / "sim_node.log").read_text()
    assert "set_io refused: FUN_SET_FLAG" in log and "pin 18 out of range" in log


@pytest.mark.ros
def test_gripper_node_grasps_and_places_through_set_io(launch: Any, cell: Cell) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    from ur5_sim_bridge.conversions import pose_msg

    sup = launch("sim_io", [*SIM_OVERRIDES, ("gripper_node", "object_pose_topic", "/klsac/sim/object_pose"),
                            ("gripper_node", "diagnostics_period", 0.2)], only=["sim_node", "gripper_node"])
    diags: dict[str, str] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name.startswith("gripper_node"):
                diags.update({kv.key: kv.value for kv in st.values})

    cell.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    assert cell.wait(lambda: cell.status and cell.q is not None and cell.cube is not None
                     and diags.get("calls_ok") == "1", 60.0), logs_of(sup)  # opened once at start
    failures = diags["call_failures"]  # retries while sim_node's service was not up yet
    # malformed inputs are logged, counted and dropped; the node goes on (it grasps below)
    bad_js = cell.node.create_publisher(JointState, "/joint_states", 10)
    bad_pose = cell.node.create_publisher(PoseStamped, "/klsac/sim/object_pose", 10)
    bad_target = cell.node.create_publisher(PoseStamped, "/klsac/task/target_pose", 10)
    stamp = cell.status[-1].header.stamp
    assert cell.wait(lambda: bad_js.get_subscription_count() > 0 and bad_pose.get_subscription_count() > 0
                     and bad_target.get_subscription_count() > 0)
    bad_js.publish(JointState(name=list(JOINT_NAMES[:5]), position=[0.0] * 5))
    bad_pose.publish(pose_msg([0.4, 0.0, 0.02], stamp, "camera_color_optical_frame"))
    bad_target.publish(pose_msg([math.nan, 0.0, 0.02], stamp, "base_link"))
    assert cell.wait(lambda: all(int(diags.get(f"dropped_{k}", 0)) >= 1
                                 for k in ("joint_states", "object_pose", "target_pose"))), diags
    cube = cell.cube.copy()
    targets: list[Any] = []
    cell.node.create_subscription(PoseStamped, "/klsac/task/target_pose", targets.append, 10)
    assert cell.wait(lambda: bool(targets))
    p = targets[-1].pose.position
    target = np.array([p.x, p.y, p.z])
    cell.move_to(cube + [0.0, 0.0, 0.06])
    assert not cell.status[-1].grasped
    cell.move_to(cube)  # within grasp_radius: gripper_node closes through set_io
    assert cell.wait(lambda: cell.status[-1].grasped, 10.0), logs_of(sup)
    assert cell.wait(lambda: bool(cell.io) and cell.io[-1].digital_out_states[16].state)
    cell.move_to(cube + [0.0, 0.0, 0.06])
    cell.move_to(target + [0.0, 0.0, 0.06], max_steps=10)
    assert cell.status[-1].grasped, logs_of(sup)
    # down onto the target: gripper_node opens once the held cube is within success_tolerance
    cell.move_to(target + [0.0, 0.0, 0.004], until=lambda: not cell.status[-1].grasped)
    assert cell.wait(lambda: not cell.status[-1].grasped, 10.0), logs_of(sup)
    assert cell.wait(lambda: cell.status[-1].success), logs_of(sup)
    assert cell.wait(lambda: diags.get("calls_ok") == "3" and diags.get("commanded") == "open"), diags
    assert diags["call_failures"] == failures and sup.exited() == []
    log = (sup.log_dir / "gripper_node.log").read_text()
    assert "close: gripper centre" in log and "open: held cube" in log


@pytest.mark.ros
def test_gripper_node_retries_a_failed_call(ros: Any) -> None:
    """A set_io answered ``success: false`` is retried every ``retry_period`` until it holds."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from klsac_ros.gripper_node import GripperNode
    from ur_msgs.srv import SetIO

    answers, calls = [False, False], []

    def on_set_io(request: Any, response: Any) -> Any:
        calls.append((request.fun, request.pin, request.state, time.monotonic()))
        response.success = answers.pop(0) if answers else True
        return response

    driver = Node("fake_io_controller")
    driver.create_service(SetIO, "/retry_test/set_io", on_set_io)
    node = GripperNode(parameter_overrides=[
        Parameter("set_io_service", value="/retry_test/set_io"), Parameter("retry_period", value=0.2),
        Parameter("require_program_running", value=False),
        *(Parameter(f"{k}_topic", value=f"/retry_test/{k}") for k in ("joint_states", "object_pose", "target")),
    ])
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while node.acknowledged is not False and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert node.acknowledged is False  # open_on_start went through on the third call
        assert [c[:3] for c in calls] == [(1, 16, 0.0)] * 3 and node.calls_ok == 1
        assert node.call_failures >= 2  # (+1 if the first try came before the service was discovered)
        assert all(b[3] - a[3] >= 0.19 for a, b in zip(calls, calls[1:]))  # retry_period apart
    finally:
        executor.shutdown()
        node.destroy_node()
        driver.destroy_node()


def test_gripper_node_calls_set_io_only_while_the_robot_program_runs(ros: Any) -> None:
    """``require_program_running`` (default): no set_io call before the driver's latched
    ``robot_program_running`` says true, none while it says false, and the standing decision
    (here open_on_start) goes out once it is true again; a client of the documented topic."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    from klsac_ros.gripper_node import GripperNode
    from ur_msgs.srv import SetIO

    calls: list[float] = []

    def on_set_io(request: Any, response: Any) -> Any:
        calls.append(time.monotonic())
        response.success = True
        return response

    driver = Node("fake_driver")
    driver.create_service(SetIO, "/prog_test/set_io", on_set_io)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    running = driver.create_publisher(Bool, "/prog_test/robot_program_running", latched)
    node = GripperNode(parameter_overrides=[
        Parameter("set_io_service", value="/prog_test/set_io"), Parameter("retry_period", value=0.1),
        Parameter("program_running_topic", value="/prog_test/robot_program_running"),
        *(Parameter(f"{k}_topic", value=f"/prog_test/{k}") for k in ("joint_states", "object_pose", "target")),
    ])
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    executor.add_node(node)

    def spin(seconds: float, until: Any = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            executor.spin_once(timeout_sec=0.02)

    try:
        spin(1.5)  # the service is there; no program state yet
        assert calls == [] and node.program_running is None and node.held_calls > 0
        values = node.diagnostics()[2]
        assert values["program_running"] is None and values["held_calls"] == node.held_calls
        running.publish(Bool(data=False))
        spin(1.0)
        assert calls == [] and node.program_running is False and node.acknowledged is None
        running.publish(Bool(data=True))
        spin(5.0, until=lambda: node.acknowledged is False)
        assert len(calls) == 1 and node.acknowledged is False  # the open of open_on_start, once
        assert node.diagnostics()[2]["program_running"] is True
    finally:
        executor.shutdown()
        node.destroy_node()
        driver.destroy_node()


@pytest.mark.ros
def test_gripper_node_yaml_keys_are_declared_with_the_right_types(workspace: Path) -> None:
    import yaml

    from klsac_ros.gripper_node import GRIPPER_PARAMETERS

    specs = {s.name: s for s in GRIPPER_PARAMETERS}
    params = yaml.safe_load((ROOT / "src" / "klsac_ros" / "config" / "gripper_node.yaml").read_text())["/**"]["ros__parameters"]
    for key, value in params.items():
        assert key in specs, key
        assert type(value) is type(specs[key].default), key


def test_io_states_report_the_gripper_output_as_set_io_left_it(workspace: Path) -> None:
    """What policy_node reads back (``grasp_source: io_states``): the outputs of an IOStates
    built as the driver fills it, after the SetIO requests that close / open the gripper."""
    from ur5_sim_bridge.conversions import io_states_msg, io_states_outputs
    from ur_msgs.msg import Analog, Digital, IOStates

    for gio in (GripperIO(), GripperIO(pin=3, close_state=0.0), GripperIO(fun=3, pin=1, close_state=0.5)):
        bank = IOBank()
        for close in (True, False, True):
            bank.apply(gio.fun, gio.pin, gio.state_for(close))
            msg = io_states_msg(IOStates, Digital, Analog, bank.digital_out, bank.analog_out)
            assert gio.closed_in(*io_states_outputs(msg)) is close, (gio, close)
    assert GripperIO().closed_in({}, {}) is None  # the gripper's pin is not reported
    msg = IOStates(digital_out_states=[Digital(pin=16, state=True), Digital(pin=16, state=False)])
    with pytest.raises(ValueError, match="digital_out_states: pin 16 listed twice"):
        io_states_outputs(msg)
    msg = IOStates(analog_out_states=[Analog(pin=0, state=math.nan)])
    with pytest.raises(ValueError, match="analog_out_states"):
        io_states_outputs(msg)


def test_policy_node_reads_the_output_gripper_node_sets() -> None:
    """One wiring: the gripper output in policy_node.yaml (read back from io_states) is the one
    gripper_node.yaml sets, and both nodes declare it from the same table."""
    import yaml

    from klsac_ros.gripper_node import GRIPPER_PARAMETERS
    from klsac_ros.params import GRIPPER_IO_PARAMETERS, POLICY_PARAMETERS

    cfg = ROOT / "src" / "klsac_ros" / "config"
    policy = yaml.safe_load((cfg / "policy_node.yaml").read_text())["/**"]["ros__parameters"]
    gripper = yaml.safe_load((cfg / "gripper_node.yaml").read_text())["/**"]["ros__parameters"]
    for spec in GRIPPER_IO_PARAMETERS:
        assert policy[spec.name] == gripper[spec.name], spec.name
        assert spec in POLICY_PARAMETERS and spec in GRIPPER_PARAMETERS
