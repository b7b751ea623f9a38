"""The "real driver" contract: a UR-driver client moves the simulated arm.

The client (``ur_driver_client.py``) imports nothing of this project. It reads
``/joint_states`` by joint name and moves the arm through
``/forward_position_controller/commands`` and
``/scaled_joint_trajectory_controller/joint_trajectory``; wrong-length forward commands and
trajectories naming unknown joints are dropped with a warning, and the node keeps going.
"""

from __future__ import annotations

import random
import time
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of
from ur_driver_client import UR_JOINTS, URDriverClient

TOL = 2e-3  # rad


def _reach(client: URDriverClient, target: list[float], timeout: float) -> bool:
    return client.spin_until(lambda: np.max(np.abs(np.subtract(client.joints(), target))) < TOL, timeout)


pytestmark = pytest.mark.serial  # command rates against wall-clock time are measured


@pytest.mark.ros
def test_ur_driver_client_moves_simulated_arm(ros, launch) -> None:  # type: ignore[no-untyped-def]
    sup = launch(
        "sim_ground_truth",
        [("sim_node", "lockstep", False), ("sim_node", "end_episodes", False), ("sim_node", "publish_camera", False)],
        only=["sim_node"],
    )
    client = URDriverClient()
    try:
        assert client.spin_until(lambda: client.joint_state_count > 3, 60.0), logs_of(sup)
        assert sorted(client.joint_state_names) == sorted(UR_JOINTS)
        assert client.spin_until(lambda: client.tcp_pose is not None, 5.0)
        assert client.tcp_pose is not None and client.tcp_pose.header.frame_id == "base"
        home = client.joints()

        # forward position controller: absolute targets in the documented order
        target = list(np.add(home, [0.15, -0.1, 0.1, 0.1, -0.1, 0.2]))
        client.send_forward(target)
        assert _reach(client, target, 10.0), (client.joints(), target, logs_of(sup))

        # wrong lengths are dropped (the driver does the same): the arm stays where it is
        before = client.joints()
        client.send_forward(target[:5])
        client.send_forward([*target, 0.0])
        count = client.joint_state_count
        assert client.spin_until(lambda: client.joint_state_count > count + 10, 10.0)
        np.testing.assert_allclose(client.joints(), before, atol=TOL)

        # scaled joint trajectory controller: joints by name, in any order, timed
        goal = list(np.add(home, [-0.2, 0.1, -0.15, 0.0, 0.1, -0.2]))
        order = list(range(6))
        random.Random(3).shuffle(order)
        t0 = time.monotonic()
        client.send_trajectory([UR_JOINTS[i] for i in order], [goal[i] for i in order], 1.0)
        start = np.array(client.joints())
        client.spin_until(lambda: time.monotonic() - t0 > 0.4, 2.0)
        mid = np.array(client.joints())
        # halfway through: moving towards the goal but not there yet (time_from_start = 1 s)
        assert np.max(np.abs(mid - goal)) > 0.02 and np.max(np.abs(mid - start)) > 0.02
        assert _reach(client, goal, 10.0), (client.joints(), goal, logs_of(sup))

        # unknown joint names: dropped, node alive, arm unchanged
        client.send_trajectory([*UR_JOINTS[:5], "gripper_joint"], home, 0.5)
        count = client.joint_state_count
        assert client.spin_until(lambda: client.joint_state_count > count + 10, 10.0)
        np.testing.assert_allclose(client.joints(), goal, atol=TOL)

        # issue 16 #1: finite values whose sum overflows (1e308 x 6) by both controllers: the
        # node keeps serving and moves at most one step per control period, inside the limits
        for send in (lambda: client.send_forward([1e308] * 6),
                     lambda: client.send_trajectory(list(UR_JOINTS), [-1e308] * 6, 0.5)):
            send()
            count = client.joint_state_count
            assert client.spin_until(lambda c=count: client.joint_state_count > c + 10, 10.0), logs_of(sup)
            q = np.array(client.joints())
            assert np.all(np.abs(q) <= 2 * np.pi + 0.05) and abs(q[2]) <= np.pi + 0.05, q

        # issue 15 #4: the driver's stand-in publishes robot_program_running (latched) and,
        # like the driver, does not move while the program is stopped
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import Bool

        running: list[bool] = []
        client.create_subscription(Bool, "/io_and_status_controller/robot_program_running",
                                   lambda m: running.append(bool(m.data)),
                                   QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert client.spin_until(lambda: running == [True], 10.0), running
        params = client.create_client(SetParameters, "/sim_node/set_parameters")
        assert params.wait_for_service(10.0)

        def set_running(value: bool) -> None:
            fut = params.call_async(SetParameters.Request(parameters=[Parameter(
                name="program_running", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))]))
            assert client.spin_until(fut.done, 10.0) and fut.result().results[0].successful
            assert client.spin_until(lambda: running[-1] is value, 10.0)

        set_running(False)
        before = np.array(client.joints())
        client.send_forward(list(np.add(home, [0.1, 0, 0, 0, 0, 0])))
        count = client.joint_state_count
        assert client.spin_until(lambda: client.joint_state_count > count + 10, 10.0)
        np.testing.assert_allclose(client.joints(), before, atol=TOL)  # no motion while stopped
        set_running(True)
        target = list(np.add(home, [0.1, 0, 0, 0, 0, 0]))
        client.send_forward(target)
        assert _reach(client, target, 10.0), (client.joints(), target)
        assert sup.exited() == []
    finally:
        client.destroy_node()
    log = (sup.log_dir / "sim_node.log").read_text()
    assert "forward command has 5 values" in log or "command dropped" in log


@pytest.mark.ros
def test_lockstep_one_control_step_per_command(ros, launch) -> None:  # type: ignore[no-untyped-def]
    sup = launch("sim_ground_truth", [("sim_node", "publish_camera", False), ("sim_node", "reset_rate_limit", 2.0)],
                 only=["sim_node"])
    client = URDriverClient()
    try:
        assert client.spin_until(lambda: client.joint_state_count > 0, 60.0), logs_of(sup)
        home = client.joints()
        far = list(np.add(home, [0.5, 0, 0, 0, 0, 0]))
        positions = []
        for _ in range(3):
            count = client.joint_state_count
            client.send_forward(far)
            assert client.spin_until(lambda c=count: client.joint_state_count > c, 10.0)
            positions.append(client.joints()[0])
        # each command advances exactly one step of at most max_joint_step (0.12 rad)
        steps = np.diff([home[0], *positions])
        np.testing.assert_allclose(steps, 0.12, atol=5e-3)
        # issue 16 #1: a command whose sum overflows is one clamped step, not the node's end
        for value in (1e308, -1e308):
            before = np.array(client.joints())
            count = client.joint_state_count
            client.send_forward([value] * 6)
            assert client.spin_until(lambda c=count: client.joint_state_count > c, 10.0), logs_of(sup)
            assert np.max(np.abs(np.array(client.joints()) - before)) <= 0.12 + 5e-3
        # issue 16 #9: a flood of reset calls is rate limited (here 2/s, burst 4), not obeyed
        from klsac_interfaces.srv import ResetEpisode

        reset = client.create_client(ResetEpisode, "/klsac/sim/reset")
        assert reset.wait_for_service(10.0)
        answers = []
        t0 = time.monotonic()
        for group in range(6):  # groups within the service queue's depth
            futures = [reset.call_async(ResetEpisode.Request(seed=10 * group + i)) for i in range(8)]
            assert client.spin_until(lambda fs=futures: all(f.done() for f in fs), 30.0)
            answers += [f.result() for f in futures]
        elapsed = time.monotonic() - t0
        accepted = sum(a.success for a in answers)
        assert accepted <= 4 + 2 * elapsed + 1, (accepted, elapsed)
        assert any("rate limited" in a.message for a in answers)
        # issue 15 #5: sim_node's /diagnostics counts them
        from diagnostic_msgs.msg import DiagnosticArray

        diags: list[dict[str, str]] = []
        client.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(
            {kv.key: kv.value for kv in st.values} for st in m.status if st.name == "sim_node: simulated UR5"), 10)
        assert client.spin_until(lambda: bool(diags), 5.0)
        assert int(diags[-1]["resets_refused"]) == len(answers) - accepted and diags[-1]["program_running"] == "true"
        assert sup.exited() == []
    finally:
        client.destroy_node()


@pytest.mark.ros
def test_sim_counts_commands_replaced_before_their_control_tick(ros: Any) -> None:
    """Issue 16 #8: in real time sim_node executes the newest command at each control tick.
    A command that a newer one replaced before its tick is counted in /diagnostics
    (``commands_superseded``), not dropped silently; one executed is never counted."""
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from ur5_sim_bridge.sim_node import SimNode

    node = SimNode(parameter_overrides=[Parameter("lockstep", value=False), Parameter("publish_camera", value=False),
                                        Parameter("end_episodes", value=False)])
    try:
        home = node.env.joint_positions()

        def send(dq: float) -> None:
            node._on_forward(Float64MultiArray(data=[float(home[0] + dq), *map(float, home[1:])]))

        counts = lambda: (node.diagnostics()[2]["commands_superseded"], node.diagnostics()[2]["steps_total"])  # noqa: E731
        assert counts() == (0, 0)
        send(0.01)
        node._on_control_timer()  # executed: nothing replaced
        assert counts() == (0, 1)
        for i in range(1, 5):  # four within one period: three never run
            send(0.01 + 0.001 * i)
        node._on_control_timer()
        assert counts() == (3, 2)
        node._on_control_timer()  # holding the last command is not a new one
        send(0.02)
        assert counts() == (3, 3)
        assert node.diagnostics()[2]["commands_lost"] == 0
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_sim_applies_a_command_received_before_the_tick_in_that_tick(ros: Any) -> None:
    """In real time a command that reached sim_node before a control tick is executed in
    that tick, as the driver's controller takes the newest command at each cycle. rclpy's
    executor runs a ready timer before a ready subscription, so a command that arrived while
    the node was busy (a camera render) used to wait one more tick: in the cell test one
    policy action was executed every 2-3 control steps. Here the message is delivered over
    DDS while the node does not spin, then one tick runs: it must move the arm there."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ur5_sim_bridge.conversions import JOINT_NAMES
    from ur5_sim_bridge.sim_node import SimNode

    node = SimNode(parameter_overrides=[Parameter("lockstep", value=False), Parameter("publish_camera", value=False),
                                        Parameter("end_episodes", value=False)])
    client = Node("jtc_client")
    try:
        pub = client.create_publisher(JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", 10)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() > 0
        home = np.array(node.env.joint_positions())
        goal = home + np.array([0.05, -0.03, 0.04, 0.0, 0.0, 0.02])
        msg = JointTrajectory(joint_names=list(JOINT_NAMES))
        msg.points = [JointTrajectoryPoint(positions=[float(v) for v in goal])]
        msg.points[0].time_from_start.nanosec = 20_000_000  # within one 41.7 ms control period
        pub.publish(msg)
        time.sleep(0.5)  # delivered to the subscription's queue; the node's callback never ran
        node._on_control_timer()
        d = node.diagnostics()[2]
        assert d["steps_total"] == 1, d  # not a resting tick: the command was there
        np.testing.assert_allclose(node.env.joint_positions(), goal, atol=5e-3)
        node._on_control_timer()  # the same command is not taken twice (holding it is a step)
        assert node.diagnostics()[2]["commands_superseded"] == 0
    finally:
        client.destroy_node()
        node.destroy_node()
