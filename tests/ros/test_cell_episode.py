"""Issue 15, "done when": the cell's nodes through a whole episode, in real time.

``sim_node`` stands in for the UR driver and the camera exactly as a cell would see them: it
publishes ``/joint_states``, the latched ``robot_program_running``, the speed scaling, the
D435i's colour/depth topics, serves ``/io_and_status_controller/set_io`` and closes its
gripper *only* when the tool output is set (``gripper_mode: io``), and moves only on the
scaled JTC topic. The profile ``sim_io`` runs the cell's nodes against it: ``object_localizer``
(ArUco + depth on the rendered frames), ``policy_node`` with the shipped grasp policy
(``models/ur5_grasp``) in real time, and ``gripper_node`` calling ``set_io`` by the grasp rule.
This client reads only the driver's documented topics, the task status and the driver's
``program_running`` stand-in parameter.

What is checked: while the robot program is stopped no trajectory reaches the controller;
once it runs the policy commands; the program stopped mid-episode stops the commands within
``input_timeout``; resumed, the episode goes on, the gripper closes through the tool output
and, when the cube ends on the target, has opened through it again (the ``real`` profile's
nodes differ only in their inputs: the task status and the target come from the simulator
here), and the cube ends on the target (docs/real_cell.md has the measurements: the policies
before 2026-12-23 placed this layout in about 2 of 5 runs, and the test reported that as an
expected failure).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from ros_helpers import logs_of, spin_for, spin_until

ROOT = Path(__file__).resolve().parents[2]
JTC = "/scaled_joint_trajectory_controller/joint_trajectory"
TOOL_OUT = 16  # ur_msgs PIN_TOOL_DOUT0: gripper_node's default pin


@pytest.mark.ros
@pytest.mark.serial  # a real-time episode
def test_shipped_policy_places_on_the_cell_stand_in_and_obeys_the_program_state(ros: Any, launch: Any) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Bool
    from trajectory_msgs.msg import JointTrajectory

    from klsac_interfaces.msg import TaskStatus
    from ur5_sim_bridge.conversions import record_qos
    from ur_msgs.msg import IOStates

    sup = launch("sim_io", [("sim_node", "program_running", False),  # the pendant's program not started
                            ("policy_node", "checkpoint", str(ROOT / "models" / "ur5_grasp"))])
    node = Node("cell_client")
    commands: list[float] = []  # receipt times of the controller's trajectories
    status: list[Any] = []
    tool_out: list[bool] = []
    running: list[bool] = []
    node.create_subscription(JointTrajectory, JTC, lambda m: commands.append(time.monotonic()), 10)
    node.create_subscription(TaskStatus, "/klsac/task/status", status.append, record_qos())
    node.create_subscription(IOStates, "/io_and_status_controller/io_states",
                             lambda m: tool_out.append(bool(m.digital_out_states[TOOL_OUT].state)), 10)
    node.create_subscription(Bool, "/io_and_status_controller/robot_program_running",
                             lambda m: running.append(bool(m.data)),
                             QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    params = node.create_client(SetParameters, "/sim_node/set_parameters")
    try:
        assert spin_until(node, lambda: bool(status) and running == [False] and params.service_is_ready()
                          and node.count_subscribers(JTC) > 0 and bool(tool_out), 90.0), logs_of(sup)

        def set_running(value: bool) -> float:
            fut = params.call_async(SetParameters.Request(parameters=[Parameter(
                name="program_running", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))]))
            assert spin_until(node, fut.done, 10.0) and fut.result().results[0].successful
            assert spin_until(node, lambda: running[-1] is value, 10.0)
            return time.monotonic()

        # the perception and the policy are up (their logs) but the program is stopped: nothing
        assert spin_until(node, lambda: "program_not_running" in (sup.log_dir / "policy_node.log").read_text(),
                          60.0), logs_of(sup)
        spin_for(node, 1.0)
        assert commands == [], "a trajectory while the robot program was stopped"
        set_running(True)
        assert spin_until(node, lambda: len(commands) >= 3, 30.0), logs_of(sup)
        assert not status[-1].terminated and not status[-1].truncated
        stopped = set_running(False)  # mid-episode
        spin_for(node, 1.5)
        late = [t - stopped for t in commands if t > stopped + 0.5]  # policy_node input_timeout 0.5 s
        assert late == [], f"trajectories {late} s after the program stopped"
        step = status[-1].step
        set_running(True)
        n = len(commands)
        assert spin_until(node, lambda: len(commands) > n, 10.0), "no command after the program resumed"
        assert spin_until(node, lambda: status[-1].terminated or status[-1].truncated, 60.0), logs_of(sup)
        final = status[-1]
        assert final.step > step and any(s.grasped for s in status), (final, logs_of(sup))
        # closed through set_io by gripper_node's rule: the stand-in's own account (io_states
        # is periodic, a short close can fall between two messages)
        sim_log = (sup.log_dir / "sim_node.log").read_text()
        closed_at = sim_log.find("PIN_TOOL_DOUT0 = 1 -> gripper closed, cube grasped")
        assert closed_at >= 0, sim_log
        assert "close: gripper centre" in (sup.log_dir / "gripper_node.log").read_text()
        # the shipped policy places this layout on the stand-in (6 of 6 runs since the
        # 2026-12-23 models, with two training jobs beside it; before: about 2 of 5, see
        # docs/real_cell.md)
        assert final.success, (f"not placed on the cell stand-in: cube {final.object_target_distance:.3f} m from "
                               f"the target at step {final.step}", logs_of(sup))
        # opened through set_io at the target (gripper_node's rule can see the held cube there
        # a little after the episode's last step)
        assert spin_until(node, lambda: (sup.log_dir / "sim_node.log").read_text().find(
            "PIN_TOOL_DOUT0 = 0 -> gripper open", closed_at) > closed_at, 5.0), sim_log
        assert spin_until(node, lambda: tool_out[-1] is False, 5.0)
        assert sup.exited() == []
        assert "open: held cube" in (sup.log_dir / "gripper_node.log").read_text()
    finally:
        node.destroy_node()
