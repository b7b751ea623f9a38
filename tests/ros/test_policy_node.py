"""policy_node as its own process, fed by this test: commands, safety and bad input.

Every bad input must be logged (throttled), produce no command on the UR controller topic,
and leave the node alive (checked by a good input afterwards).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_for, spin_until, write_random_checkpoint

from ur5_sim_bridge.envs.kinematics import HOME_Q, JOINT_NAMES

TIMEOUT = 0.3  # policy_node input_timeout in these tests [s]


class Feeder:
    """Publishes the policy's inputs and records what it sends."""

    def __init__(self, rclpy: Any) -> None:
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64, Float64MultiArray

        from klsac_interfaces.msg import JointIncrement

        self.node = Node("feeder")
        # the UR driver's state (io_and_status_controller publishes it latched)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.running = self.node.create_publisher(Bool, "/io_and_status_controller/robot_program_running", latched)
        self.scaling = self.node.create_publisher(Float64, "/speed_scaling_state_broadcaster/speed_scaling", 10)
        self.running.publish(Bool(data=True))
        self.js = self.node.create_publisher(JointState, "/joint_states", 10)
        from ur_msgs.msg import IOStates

        # the gripper output as the driver reports it (grasp_source io_states, use_status false)
        self.io = self.node.create_publisher(IOStates, "/io_and_status_controller/io_states", 10)
        self.gripper_closed = False
        self.obj = self.node.create_publisher(PoseStamped, "/klsac/object_pose", 10)
        self.target = self.node.create_publisher(PoseStamped, "/klsac/task/target_pose", 10)
        self.forward: list[Any] = []
        self.decisions: list[Any] = []
        self.node.create_subscription(Float64MultiArray, "/forward_position_controller/commands", self.forward.append, 10)
        self.node.create_subscription(JointIncrement, "/klsac/policy/command", self.decisions.append, 10)
        # stamps follow the wall clock (the node checks /joint_states stamps against its clock)
        self.stamp_ns = time.time_ns()

    def _stamp(self) -> Any:
        from ur5_sim_bridge.conversions import ns_to_time

        return ns_to_time(self.stamp_ns)

    def poses(self, frame: str = "base_link") -> None:
        from ur5_sim_bridge.conversions import pose_msg

        self.obj.publish(pose_msg([0.45, 0.1, 0.02], self._stamp(), frame))
        self.target.publish(pose_msg([0.40, 0.0, 0.02], self._stamp(), "base_link"))

    def joints(self, q: Any = HOME_Q, names: Any = JOINT_NAMES) -> None:
        from sensor_msgs.msg import JointState

        self.io_states()  # the driver reports its outputs continuously, next to the joints
        spin_for(self.node, 0.02)  # ... so the node has a fresh one when the joints trigger it
        msg = JointState()
        msg.header.stamp = self._stamp()
        msg.name = list(names)
        msg.position = [float(v) for v in q]
        self.js.publish(msg)

    def advance(self) -> None:
        """The next stamp: one 24 Hz period later, and never behind the wall clock."""
        self.stamp_ns = max(self.stamp_ns + 41_666_667, time.time_ns())

    def io_states(self) -> None:
        """``IOStates`` with the tool output 0 (PIN_TOOL_DOUT0, the gripper) at ``gripper_closed``."""
        from ur5_sim_bridge.conversions import io_states_msg
        from ur_msgs.msg import Analog, Digital, IOStates

        outputs = [False] * 18
        outputs[16] = self.gripper_closed
        self.io.publish(io_states_msg(IOStates, Digital, Analog, outputs, [0.0, 0.0]))

    def step(self, object_pose: bool = True, **kw: Any) -> None:
        """Fresh poses (only the target with ``object_pose=False``: the marker is hidden),
        then the gripper output and the joint states (the trigger)."""
        from ur5_sim_bridge.conversions import pose_msg

        self.advance()
        if object_pose:
            self.poses()
        else:
            self.target.publish(pose_msg([0.40, 0.0, 0.02], self._stamp(), "base_link"))
        spin_for(self.node, 0.05)
        self.joints(**kw)

    def expect_command(self, timeout: float = 3.0) -> Any:
        n = len(self.forward)
        assert spin_until(self.node, lambda: len(self.forward) > n, timeout), "no command"
        return self.forward[-1]

    def expect_silence(self, seconds: float = 0.6) -> None:
        n = len(self.forward)
        spin_for(self.node, seconds)
        assert len(self.forward) == n, "a command was sent"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory, workspace: Path) -> Path:
    return write_random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random")


def start_policy(ros: Any, launch_module: Any, checkpoint: Path,
                 extra: list[tuple[str, str, Any]] | None = None, feeder_cls: type[Feeder] | None = None,
                 ) -> tuple[Feeder, Any]:
    """policy_node alone (real time, no task status, forward-position commands, one message
    per decision) on ``checkpoint`` with ``extra`` overrides, and a Feeder it has answered."""
    sup = launch_module(
        "sim_realtime",
        [
            ("policy_node", "checkpoint", str(checkpoint)),
            ("policy_node", "use_sim_time", False),
            ("policy_node", "use_status", False),
            ("policy_node", "command_interface", "forward_position"),
            ("policy_node", "forward_rate", 0.0),  # one message per decision (streaming: its own test)
            ("policy_node", "input_timeout", TIMEOUT),
            ("policy_node", "object_hold", 0.0),
            ("policy_node", "log_throttle", 0.0),
            *(extra or []),
        ],
        only=["policy_node"],
    )
    feeder = (feeder_cls or Feeder)(ros)
    ok = spin_until(feeder.node, lambda: feeder.node.count_subscribers("/joint_states") > 0
                    and feeder.node.count_publishers("/forward_position_controller/commands") > 0, 60.0)
    assert ok, logs_of(sup)
    # discovery both ways: retry until the first command comes back
    for _ in range(40):
        feeder.step()
        if spin_until(feeder.node, lambda: len(feeder.forward) > 0, 0.5):
            break
    assert feeder.forward, logs_of(sup)
    return feeder, sup


@pytest.fixture(scope="module")
def policy(ros, launch_module, checkpoint: Path) -> Any:  # type: ignore[no-untyped-def]
    feeder, sup = start_policy(ros, launch_module, checkpoint)
    yield feeder, sup
    feeder.node.destroy_node()


def _log(sup: Any) -> str:
    return (Path(sup.log_dir) / "policy_node.log").read_text()


@pytest.mark.ros
def test_commands_are_clamped_absolute_targets(policy: Any) -> None:
    feeder, sup = policy
    for _ in range(3):
        feeder.step()
        cmd = feeder.expect_command()
        q = np.asarray(cmd.data)
        assert q.shape == (6,)
        assert np.max(np.abs(q - HOME_Q)) <= 0.12 + 1e-12
    dec = feeder.decisions[-1]
    assert dec.sent and dec.blocked_reason == "" and list(dec.name) == list(JOINT_NAMES)
    assert len(dec.observation) == 15 and dec.latency_ms > 0
    np.testing.assert_allclose(np.asarray(dec.position), np.asarray(dec.observation[:6]) + np.asarray(dec.delta))


@pytest.mark.ros
def test_joint_states_in_any_order(policy: Any) -> None:
    feeder, _ = policy
    feeder.step()
    first = np.asarray(feeder.expect_command().data)
    perm = [3, 1, 5, 0, 2, 4]
    feeder.step(q=HOME_Q[perm], names=[JOINT_NAMES[i] for i in perm])
    np.testing.assert_allclose(np.asarray(feeder.expect_command().data), first, atol=1e-9)


@pytest.mark.ros
@pytest.mark.parametrize(
    ("case", "kwargs"),
    [
        ("unknown joint names", {"names": ["a", "b", "c", "d", "e", "f"]}),
        ("missing joint", {"q": HOME_Q[:5], "names": JOINT_NAMES[:5]}),
        ("NaN joint state", {"q": [math.nan, *HOME_Q[1:]]}),
        ("length mismatch", {"q": HOME_Q[:4]}),
    ],
)
def test_bad_joint_states_send_nothing(policy: Any, case: str, kwargs: dict) -> None:
    feeder, sup = policy
    feeder.step(**kwargs)
    feeder.expect_silence()
    assert "dropped joint" in _log(sup), case
    feeder.step()  # still alive
    feeder.expect_command()
    assert sup.exited() == []


def _observer_node(launch_module: Any, checkpoint: Path, profile: str, **params: Any) -> Any:
    """A second policy_node that decides but commands nothing (``command_interface: none``):
    its decisions are the ones with ``blocked_reason == "command_interface:none"``."""
    base = {"checkpoint": str(checkpoint), "use_sim_time": False, "use_status": False,
            "command_interface": "none", "log_throttle": 0.0}
    return launch_module(profile, [("policy_node", k, v) for k, v in {**base, **params}.items()],
                         only=["policy_node"])


def _observer_decisions(feeder: Any) -> set[int]:
    """Stamps of the decisions of nodes started by ``_observer_node``."""
    from ur5_sim_bridge.conversions import stamp_to_ns

    return {stamp_to_ns(d.header.stamp) for d in feeder.decisions if d.blocked_reason == "command_interface:none"}


@pytest.mark.ros
def test_object_hold_acts_on_the_last_pose_then_stops(policy: Any, launch_module: Any, checkpoint: Path) -> None:
    """``object_hold``: a second node keeps commanding on the last object pose while no new
    one arrives (marker hidden), for at most that long; the module's node (hold 0) stops."""
    feeder, _ = policy
    hold = 2.5
    sup = _observer_node(launch_module, checkpoint, "sim_realtime", input_timeout=TIMEOUT, object_hold=hold,
                         object_max_lag=0.1)

    def decisions_sent() -> int:  # decisions of the holding node (it has no controller topic)
        return len(_observer_decisions(feeder))

    # wait until the holding node is up and deciding
    assert spin_until(feeder.node, lambda: (feeder.step(), decisions_sent() >= 2)[1], 60.0), logs_of(sup)
    from ur5_sim_bridge.conversions import pose_msg

    def step_without_object() -> None:  # the marker is hidden: target and joints only
        feeder.advance()
        feeder.target.publish(pose_msg([0.40, 0.0, 0.02], feeder._stamp(), "base_link"))
        spin_for(feeder.node, 0.05)
        feeder.joints()

    spin_for(feeder.node, TIMEOUT + 0.4)  # no object pose since: stale for hold 0, held for hold 2.5
    n_fwd, n_dec = len(feeder.forward), decisions_sent()
    step_without_object()
    assert spin_until(feeder.node, lambda: decisions_sent() > n_dec, 3.0), "the held pose was not used"
    spin_for(feeder.node, 0.3)
    assert len(feeder.forward) == n_fwd  # the node without hold sent nothing
    spin_for(feeder.node, hold)  # now older than the hold too
    n_dec = decisions_sent()
    step_without_object()
    spin_for(feeder.node, 0.6)
    assert decisions_sent() == n_dec
    assert "stale:object" in (Path(sup.log_dir) / "policy_node.log").read_text()
    sup.shutdown()


@pytest.mark.ros
def test_on_a_cell_the_grasp_comes_from_the_gripper_output(policy: Any, launch_module: Any,
                                                            checkpoint: Path) -> None:
    """use_status false (a cell): the grasp is the gripper output in the driver's io_states
    (``grasp_source: auto`` -> io_states, PIN_TOOL_DOUT0 high = closed). Without io_states
    nothing is decided; open, the perceived cube is the state's; closed and the marker
    hidden, the cube moves with the gripper centre (forward kinematics of the joints) at the
    offset of the last sighting; opened again, it stays where it was let go."""
    from ur5_sim_bridge.envs.kinematics import gripper_centre

    feeder, _ = policy
    sup = _observer_node(launch_module, checkpoint, "sim_realtime", input_timeout=TIMEOUT, object_hold=30.0,
                         object_max_lag=30.0, held_object=True)

    def observed(**kw: Any) -> np.ndarray:
        """One step; the object position the observer's actor saw in its decision on it."""
        from ur5_sim_bridge.conversions import stamp_to_ns

        feeder.step(**kw)
        stamp = feeder.stamp_ns  # the step's joint states (a late decision on an earlier one is not it)
        assert spin_until(feeder.node, lambda: stamp in _observer_decisions(feeder), 3.0), logs_of(sup)
        msg = next(d for d in feeder.decisions if stamp_to_ns(d.header.stamp) == stamp
                   and d.blocked_reason == "command_interface:none")
        return np.asarray(msg.observation[9:12])

    try:
        # up and deciding with the output open: the perceived cube
        earlier = _observer_decisions(feeder)  # an observer of an earlier test decided too
        assert spin_until(feeder.node, lambda: (feeder.step(), len(_observer_decisions(feeder) - earlier) >= 2)[1],
                          60.0), logs_of(sup)
        np.testing.assert_allclose(observed(), [0.45, 0.1, 0.02], atol=1e-9)
        # the gripper closes at the cube (last sighting at HOME), then the arm moves with the marker hidden
        feeder.gripper_closed = True
        b0 = observed()
        offset = b0 - gripper_centre(np.asarray(HOME_Q))
        q1 = np.asarray(HOME_Q) + np.array([0.1, -0.05, 0.05, 0.0, 0.0, 0.0])
        np.testing.assert_allclose(observed(object_pose=False, q=q1), gripper_centre(q1) + offset, atol=1e-6)
        # released there: the cube rests where it was let go, also once the arm moves on
        feeder.gripper_closed = False
        np.testing.assert_allclose(observed(object_pose=False, q=q1), gripper_centre(q1) + offset, atol=1e-6)
        np.testing.assert_allclose(observed(object_pose=False, q=HOME_Q), gripper_centre(q1) + offset, atol=1e-6)
        # no io_states at all: the grasp is unknown, nothing is decided
        n = len(_observer_decisions(feeder))
        feeder.advance()
        feeder.poses()
        spin_for(feeder.node, TIMEOUT + 0.2)  # the last io_states is now older than input_timeout
        feeder.advance()  # joint states of now (fresh), without io_states
        feeder.poses()
        spin_for(feeder.node, 0.05)
        from sensor_msgs.msg import JointState

        msg = JointState()
        msg.header.stamp = feeder._stamp()
        msg.name, msg.position = list(JOINT_NAMES), [float(v) for v in HOME_Q]
        feeder.js.publish(msg)
        spin_for(feeder.node, 0.6)
        assert len(_observer_decisions(feeder)) == n
        assert "stale:io_states" in (Path(sup.log_dir) / "policy_node.log").read_text()
    finally:
        feeder.gripper_closed = False
        sup.shutdown()


@pytest.mark.ros
def test_real_time_waits_at_the_cube_until_the_gripper_reports_closed(policy: Any, launch_module: Any,
                                                                       checkpoint: Path) -> None:
    """``grasp_wait`` (klsac_ros.gripper.GraspWait): in training the state after the step
    that brings the gripper within ``grasp_radius`` of the cube is already grasped, so on a
    cell a state at the cube with the gripper output still open is not answered until the
    output reports closed; at most ``grasp_wait`` seconds, then the policy acts on. Re-armed
    only once the cube is seen away from the gripper (not after a grasp, not at the target)."""
    from ur5_sim_bridge.conversions import pose_msg
    from ur5_sim_bridge.envs.config import EnvConfig
    from ur5_sim_bridge.envs.kinematics import gripper_centre

    feeder, _ = policy
    wait = 1.5
    sup = _observer_node(launch_module, checkpoint, "sim_realtime", input_timeout=TIMEOUT, object_hold=30.0,
                         object_max_lag=30.0, held_object=True, grasp_wait=wait)
    g = gripper_centre(np.asarray(HOME_Q))
    near = g + np.array([0.006, 0.0, -0.012])  # 13.4 mm from the gripper centre
    assert np.linalg.norm(near - g) < EnvConfig().grasp_radius

    def step(cube: Any) -> int:
        feeder.advance()
        feeder.obj.publish(pose_msg([float(v) for v in cube], feeder._stamp(), "base_link"))
        feeder.target.publish(pose_msg([0.40, 0.0, 0.02], feeder._stamp(), "base_link"))
        spin_for(feeder.node, 0.05)
        feeder.joints()
        return feeder.stamp_ns

    def decided(stamp: int, timeout: float = 3.0) -> bool:
        return spin_until(feeder.node, lambda: stamp in _observer_decisions(feeder), timeout)

    far = [0.45, 0.1, 0.02]
    try:
        earlier = _observer_decisions(feeder)
        assert spin_until(feeder.node, lambda: len(_observer_decisions(feeder) - earlier) >= 2
                          or not step(far), 60.0), logs_of(sup)
        assert decided(step(far))
        # at the cube, the output open: nothing decided while the gripper closes ...
        t0 = time.monotonic()
        stamps = [step(near) for _ in range(4)]
        spin_for(feeder.node, 0.3)
        assert time.monotonic() - t0 < wait and not set(stamps) & _observer_decisions(feeder), logs_of(sup)
        assert "no command: waiting:grasp" in _log(sup)
        # ... until the output reports it closed: that state is decided
        feeder.gripper_closed = True
        assert decided(step(near)), logs_of(sup)
        # released at the cube (no re-arm while it stays there): decided at once
        feeder.gripper_closed = False
        assert decided(step(near))
        # seen away from the gripper: armed again; at the cube with no close, it waits
        # grasp_wait, then acts on and says so
        assert decided(step(far))
        before = set(_observer_decisions(feeder))
        t0 = time.monotonic()
        waited: list[int] = []
        while time.monotonic() - t0 < 3 * wait + 2.0 and not _observer_decisions(feeder) - before:
            waited.append(step(near))
            spin_for(feeder.node, 0.05)
        first_decided = time.monotonic() - t0
        assert _observer_decisions(feeder) - before, logs_of(sup)
        assert wait - 0.2 <= first_decided <= wait + 1.0, (first_decided, logs_of(sup))
        assert f"did not report closed within {wait:g} s; acting on" in _log(sup)
    finally:
        feeder.gripper_closed = False
        sup.shutdown()


@pytest.mark.ros
def test_lockstep_resent_state_keeps_its_wait(policy: Any, launch_module: Any, checkpoint: Path) -> None:
    """Lock-step: the simulator re-sends an unanswered state every republish_period. While
    the marker is hidden the node waits ``object_wait`` for a same-stamp pose, then acts on
    the held one; the re-sends (more often than object_wait) must not restart that wait."""
    feeder, _ = policy
    wait = 0.8
    sup = _observer_node(launch_module, checkpoint, "sim", input_timeout=2.0, object_wait=wait, object_hold=30.0)
    from ur5_sim_bridge.conversions import pose_msg

    def decided() -> set[int]:
        return _observer_decisions(feeder)

    earlier = decided()  # decisions of other nodes of this module without a controller topic
    assert spin_until(feeder.node, lambda: (feeder.step(), len(decided() - earlier) >= 1)[1], 60.0), logs_of(sup)
    feeder.advance()
    stamp = feeder.stamp_ns
    feeder.target.publish(pose_msg([0.40, 0.0, 0.02], feeder._stamp(), "base_link"))  # no object pose
    t_end = 4 * wait
    waited = 0.0
    while stamp not in decided() and waited < t_end:
        feeder.joints()  # the re-send, every wait / 4
        spin_for(feeder.node, wait / 4)
        waited += wait / 4
    assert stamp in decided(), f"no decision on the re-sent state within {t_end} s"
    assert waited >= wait * 0.9  # it did wait for a same-stamp pose first
    sup.shutdown()


@pytest.mark.ros
def test_stale_perception_sends_nothing(policy: Any) -> None:
    feeder, sup = policy
    spin_for(feeder.node, TIMEOUT + 0.3)  # no new object pose for longer than the watchdog
    feeder.advance()
    feeder.joints()
    feeder.expect_silence()
    assert "no command: stale:object" in _log(sup)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_object_in_unknown_frame_is_dropped(policy: Any) -> None:
    feeder, sup = policy
    spin_for(feeder.node, TIMEOUT + 0.3)
    feeder.advance()
    feeder.poses(frame="camera_color_optical_frame")
    feeder.joints()
    feeder.expect_silence()
    assert "dropped object_pose" in _log(sup)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_dry_run_computes_but_sends_nothing(policy: Any) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    feeder, sup = policy
    client = feeder.node.create_client(SetParameters, "/policy_node/set_parameters")
    assert client.wait_for_service(10.0)

    def set_param(name: str, value: bool) -> bool:
        req = SetParameters.Request(parameters=[
            Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))
        ])
        fut = client.call_async(req)
        assert spin_until(feeder.node, fut.done, 10.0)
        return bool(fut.result().results[0].successful)

    def arm(value: bool) -> Any:
        from std_srvs.srv import SetBool

        arm_client = feeder.node.create_client(SetBool, "/policy_node/arm")
        assert arm_client.wait_for_service(10.0)
        fut = arm_client.call_async(SetBool.Request(data=value))
        assert spin_until(feeder.node, fut.done, 10.0)
        return fut.result()

    assert set_param("dry_run", True)  # disarming by parameter: always taken
    n = len(feeder.decisions)
    feeder.step()
    feeder.expect_silence()
    assert len(feeder.decisions) > n
    assert not feeder.decisions[-1].sent and feeder.decisions[-1].blocked_reason == "dry_run"
    # issue 16 #9: arming by a parameter write from anywhere on the domain is refused ...
    assert not set_param("dry_run", False)
    assert not set_param("deterministic", False)  # read at start only
    feeder.step()
    feeder.expect_silence()
    # ... it is the explicit, logged ~/arm call
    assert arm(True).success
    feeder.step()
    feeder.expect_command()
    assert "ARMED: commands are sent" in _log(sup)
    results = [arm(True).success for _ in range(6)]  # rate limited: 1/s, burst 2
    assert results.count(False) >= 3


@pytest.mark.ros
def test_a_dropped_object_pose_invalidates_the_previous_one(policy: Any) -> None:
    """Issue 16 #7: a pose in an unknown frame right after a good one: the good one must not
    be used any more (it was, for up to input_timeout)."""
    feeder, sup = policy
    feeder.step()
    feeder.expect_command()
    feeder.advance()
    feeder.poses(frame="camera_color_optical_frame")
    spin_for(feeder.node, 0.05)
    feeder.joints()
    feeder.expect_silence(0.2)  # < input_timeout: the earlier pose would still be fresh
    assert "dropped object_pose" in _log(sup)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_old_future_and_frozen_joint_stamps_send_nothing(policy: Any) -> None:
    """Issue 16 #7: /joint_states stamps 100 s old or ahead of the node's clock, and a frozen
    driver repeating the stamp of a state already answered, command nothing."""
    feeder, sup = policy
    for offset in (-100_000_000_000, +5_000_000_000):
        feeder.advance()
        feeder.poses()
        spin_for(feeder.node, 0.05)
        stamp = feeder.stamp_ns
        feeder.stamp_ns = stamp + offset
        feeder.joints()
        feeder.stamp_ns = stamp
        feeder.expect_silence(0.4)
    assert "stale:joint_states (stamp" in _log(sup)
    feeder.step()
    feeder.expect_command()
    for _ in range(3):  # the same stamp again: no new state
        feeder.joints()
        feeder.expect_silence(0.15)
    assert "the stamp of a state already answered" in _log(sup)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_unknown_extra_joint_is_dropped(policy: Any) -> None:
    """Issue 16 #7: a 7th joint not named in extra_joints makes the message unusable."""
    feeder, sup = policy
    feeder.step(q=[*HOME_Q, 0.0], names=[*JOINT_NAMES, "mystery_joint"])
    feeder.expect_silence()
    assert "unknown joint names ['mystery_joint']" in _log(sup)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_commands_only_while_the_robot_program_runs_and_moves(policy: Any) -> None:
    """Issue 15 #4: robot_program_running false -> no command (the driver would drop it
    and the node would count it as sent); true -> commands again; a speed scaling below
    min_speed_scaling (a paused robot) -> no command."""
    from std_msgs.msg import Bool, Float64

    feeder, sup = policy
    feeder.step()
    feeder.expect_command()
    feeder.running.publish(Bool(data=False))
    spin_for(feeder.node, 0.1)
    feeder.step()
    feeder.expect_silence()
    assert feeder.decisions[-1].blocked_reason == "program_not_running"
    assert "robot program stopped" in _log(sup)
    feeder.running.publish(Bool(data=True))
    spin_for(feeder.node, 0.1)
    feeder.step()
    feeder.expect_command()
    feeder.scaling.publish(Float64(data=0.0))
    spin_for(feeder.node, 0.1)
    feeder.step()
    feeder.expect_silence()
    assert feeder.decisions[-1].blocked_reason.startswith("speed_scaling:0.0 %")
    feeder.scaling.publish(Float64(data=100.0))
    spin_for(feeder.node, 0.1)
    feeder.step()
    feeder.expect_command()


@pytest.mark.ros
def test_diagnostics_report_counts_inputs_and_the_driver_state(policy: Any) -> None:
    """Issue 15 #5: /diagnostics at ~1 Hz with sent/blocked/dropped counts, latency, input
    ages and the driver's state; WARN while not commanding."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Bool

    feeder, _ = policy
    got: list[Any] = []
    feeder.node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)

    def latest() -> tuple[int, dict[str, str]]:
        st = [s for m in got for s in m.status if s.name == "policy_node: policy"][-1]
        return st.level[0] if isinstance(st.level, bytes) else int(st.level), {kv.key: kv.value for kv in st.values}

    feeder.step()
    feeder.expect_command()
    assert spin_until(feeder.node, lambda: any(s.name == "policy_node: policy" for m in got for s in m.status), 5.0)
    level, values = latest()
    assert level == 0 and values["program_running"] == "true" and int(values["sent"]) > 0
    assert float(values["age_joints"]) < 5.0 and float(values["latency_ms_p99"]) > 0
    feeder.running.publish(Bool(data=False))
    n = len(got)
    assert spin_until(feeder.node, lambda: len(got) > n + 1, 5.0)
    level, values = latest()
    assert level == 1 and values["program_running"] == "false"
    feeder.running.publish(Bool(data=True))
    spin_for(feeder.node, 0.1)


@pytest.mark.ros
def test_forward_position_streams_velocity_limited_setpoints_and_stops_with_the_program(
        policy: Any, launch_module: Any, checkpoint: Path) -> None:
    """Issue 15 #4: in real time the forward position controller gets setpoints at
    ``forward_rate`` whose steps respect ``velocity_limit * velocity_scale``; the stream ends
    at the decision's target (what the module's node, ``forward_rate: 0``, sends as one
    message), and stops where it is when the robot program stops."""
    from std_msgs.msg import Bool, Float64MultiArray

    feeder, _ = policy
    rate, limit = 50.0, 0.02  # 0.0004 rad per setpoint: a 0.015 rad step is ~38 setpoints
    stream: list[Any] = []
    feeder.node.create_subscription(Float64MultiArray, "/klsac_test/stream", stream.append, 100)
    sup = _observer_node(launch_module, checkpoint, "sim_realtime", command_interface="forward_position",
                         forward_topic="/klsac_test/stream", forward_rate=rate, velocity_limit=limit,
                         input_timeout=5.0)
    assert spin_until(feeder.node, lambda: feeder.node.count_publishers("/klsac_test/stream") > 0, 60.0), logs_of(sup)
    assert spin_until(feeder.node, lambda: (feeder.step(), len(stream) > 0)[1], 60.0), logs_of(sup)
    spin_for(feeder.node, 3.0)  # the streams of those decisions end
    # the arm is measured 0.1 rad away from where the last stream ended: a new stream starts there
    q = np.asarray(HOME_Q, dtype=np.float64) + np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    n_stream = len(stream)
    feeder.step(q=q)  # one state: one decision of each node
    target = np.asarray(feeder.expect_command().data)
    spin_for(feeder.node, 2.5)
    points = [np.asarray(m.data) for m in stream[n_stream:]]
    assert len(points) >= 10, (len(points), target - q)
    prev = q
    for p in points:
        assert np.max(np.abs(p - prev)) <= limit / rate + 1e-9
        prev = p
    np.testing.assert_allclose(points[-1], target, atol=1e-12)

    n_stream = len(stream)
    feeder.step()  # HOME: 0.1 rad from the last setpoint, a new stream from HOME
    assert spin_until(feeder.node, lambda: len(stream) >= n_stream + 3, 3.0), "no new stream"
    feeder.running.publish(Bool(data=False))  # mid-stream: the program stops
    spin_for(feeder.node, 0.3)
    n_after = len(stream)
    spin_for(feeder.node, 1.0)
    assert len(stream) == n_after, "setpoints after the program stopped"
    assert n_after - n_stream < len(points) - 3, "the stream ran to its end"
    assert "stream_stopped:program_not_running" in (Path(sup.log_dir) / "policy_node.log").read_text()
    feeder.running.publish(Bool(data=True))
    spin_for(feeder.node, 0.1)
    sup.shutdown()
