"""Parameter table of the policy node (declared with descriptors).

Kept apart from the nodes so that the defaults, the ranges and ``config/*.yaml`` can be
checked without a running graph.
"""

from __future__ import annotations

import math

from klsac_common.params import ParamSpec
from ur5_sim_bridge.ur_io import FUN_SET_DIGITAL_OUT, PIN_TOOL_DOUT0

__all__ = ["GRIPPER_IO_PARAMETERS", "POLICY_PARAMETERS", "PROGRAM_RUNNING_PARAMETERS", "UR_CONTROLLERS", "initial_joint_controller"]

#: Which UR output drives the gripper (``ur5_sim_bridge.ur_io.GripperIO``): gripper_node
#: sets it through SetIO, policy_node reads it back from ``IOStates`` (``grasp_source``).
GRIPPER_IO_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("gripper_io_fun", FUN_SET_DIGITAL_OUT, "SetIO fun of the gripper output (1 FUN_SET_DIGITAL_OUT, "
              "3 FUN_SET_ANALOG_OUT)", (1, 3)),
    ParamSpec("gripper_io_pin", PIN_TOOL_DOUT0, "SetIO pin of the gripper output (16 = PIN_TOOL_DOUT0)", (0, 17)),
    ParamSpec("gripper_close_state", 1.0, "SetIO state that closes the gripper (open: 0.0, or 1.0 when this is 0)"),
)


#: The driver's program state, read by policy_node (commands) and gripper_node (set_io calls).
PROGRAM_RUNNING_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("program_running_topic", "io_and_status_controller/robot_program_running",
              "std_msgs/Bool of the UR driver (latched): the External Control program runs"),
    ParamSpec("require_program_running", True, "act (commands, set_io calls) only while program_running_topic "
              "says true (no message yet = not running); false for bag replays without the driver's topics"),
)

POLICY_PARAMETERS: tuple[ParamSpec, ...] = (
    # policy
    ParamSpec("checkpoint", "", "klsac_core checkpoint directory (ActorPolicy.from_checkpoint)"),
    ParamSpec(
        "signing_key_file",
        "",
        "file with the checkpoint signing key: only a checkpoint signed with it loads (klsac sign / "
        "klsac export --key-file / trainer_node signing_key_file); '' = no signature check",
    ),
    ParamSpec("deterministic", True, "use the mean action (tanh(mu)) instead of sampling"),
    ParamSpec("seed", 0, "seed of the action sampler when deterministic is false", (0, 2**31 - 1)),
    ParamSpec("torch_threads", 1, "torch intra-op threads of the actor (1: lowest latency)", (1, 64)),
    ParamSpec(
        "sched_priority",
        0,
        "SCHED_FIFO priority of the node's process (0: normal scheduling); needs CAP_SYS_NICE. "
        "Keeps other processes from delaying a decision (the p99 latency on a busy machine)",
        (0, 99),
    ),
    ParamSpec("env_config", "", "ur5_sim_bridge EnvConfig YAML ('' = defaults): step size, bounds"),
    ParamSpec(
        "extra_joints",
        "",
        "comma-separated joint names /joint_states may carry besides the six UR joints (e.g. a "
        "gripper's finger joint); a message with any other name is dropped",
    ),
    # timing
    ParamSpec(
        "mode",
        "realtime",
        "realtime: decide every decision_period on the newest inputs; lockstep: decide once per "
        "new /joint_states stamp, with every sim input carrying that stamp",
        choices=("realtime", "lockstep"),
    ),
    ParamSpec("decision_period", 0.1, "realtime: seconds between decisions", (0.0, 60.0)),
    ParamSpec(
        "input_timeout",
        0.5,
        "watchdog [s]: realtime, maximum age of every input; lockstep, how long to wait for "
        "inputs with the state's stamp",
        (0.001, 3600.0),
    ),
    ParamSpec("object_max_lag", 0.5, "perception: maximum (state stamp - object stamp) [s]", (0.0, 3600.0)),
    ParamSpec(
        "object_hold",
        0.0,
        "perception: keep acting on the last object pose for up to this long [s] when no newer "
        "one arrives (near the cube the gripper hides its marker from the camera; the cube does "
        "not move unless pushed or grasped); 0 = off: a pose older than input_timeout / "
        "object_max_lag stops the commands",
        (0.0, 3600.0),
    ),
    ParamSpec(
        "held_object",
        True,
        "while the task status reports a grasp and the object pose is not of this state (the closed "
        "gripper hides the marker), the object moves with the gripper: the last perceived offset to "
        "the gripper centre is kept (klsac_ros.state.HeldObject); the grasp comes from grasp_source",
    ),
    ParamSpec(
        "grasp_source",
        "auto",
        "held_object: whether the gripper holds the object, from the task status (status: the "
        "simulator's TaskStatus.grasped) or from the UR controller's io_states (io_states: the gripper "
        "output gripper_io_fun / gripper_io_pin is at gripper_close_state; what a cell reports); auto = "
        "status with use_status, else io_states",
        choices=("auto", "status", "io_states"),
    ),
    ParamSpec(
        "grasp_wait",
        1.0,
        "real time with held_object: do not answer a state at which gripper_node closes the gripper "
        "(cube within EnvConfig.grasp_radius) until grasp_source reports it closed, at most this long "
        "[s] (0: off); in training the state after that step is already grasped (klsac_ros.gripper.GraspWait)",
        (0.0, 60.0),
    ),
    ParamSpec("io_states_topic", "io_and_status_controller/io_states",
              "ur_msgs/IOStates of the UR driver (grasp_source io_states)"),
    *GRIPPER_IO_PARAMETERS,
    ParamSpec(
        "object_wait",
        0.0,
        "perception: wait this long [s] for an object pose with the state's own stamp first",
        (0.0, 10.0),
    ),
    # inputs
    ParamSpec("object_source", "perception", "object pose from", choices=("perception", "ground_truth")),
    ParamSpec("gripper_source", "fk", "gripper centre from: fk (of the joints), tcp_pose (the UR driver's flange "
              "pose), camera (the gripper's marker, object_localizer with its id on gripper_pose_topic)",
              choices=("fk", "tcp_pose", "camera")),
    ParamSpec("tcp_offset", math.nan, "tcp_pose: flange -> gripper centre along tool z [m] (NaN: URDF)"),
    ParamSpec("use_status", True, "wait for /klsac/task/status and send nothing once an episode ended"),
    ParamSpec("joint_states_topic", "joint_states", "sensor_msgs/JointState input"),
    ParamSpec("tcp_pose_topic", "tcp_pose_broadcaster/pose", "geometry_msgs/PoseStamped input"),
    ParamSpec("gripper_pose_topic", "klsac/gripper_pose",
              "camera: geometry_msgs/PoseStamped of the gripper's marker (object_localizer, orientation: full)"),
    ParamSpec("gripper_marker_offset", [math.nan, math.nan, math.nan],
              "camera: the gripper centre in the frame of the reported marker pose [m] (NaN: from env_config's "
              "gripper_marker_mount and tcp_offset)"),
    ParamSpec("object_pose_topic", "klsac/object_pose", "perception object pose input"),
    ParamSpec("ground_truth_topic", "klsac/sim/object_pose", "simulator ground-truth object pose"),
    ParamSpec("target_topic", "klsac/task/target_pose", "geometry_msgs/PoseStamped target input"),
    ParamSpec("obstacles_topic", "klsac/task/obstacles", "geometry_msgs/PoseArray obstacles input"),
    ParamSpec("status_topic", "klsac/task/status", "klsac_interfaces/TaskStatus input"),
    ParamSpec("speed_scaling_topic", "speed_scaling_state_broadcaster/speed_scaling",
              "std_msgs/Float64 of the UR driver: execution speed [%] (slider x target fraction)"),
    *PROGRAM_RUNNING_PARAMETERS,
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages", (0.05, 60.0)),
    ParamSpec("min_speed_scaling", 1.0, "no command while the reported speed scaling [%] is below this (a "
              "paused or slowed robot would queue targets it cannot follow)", (0.0, 100.0)),
    # outputs
    ParamSpec(
        "command_interface",
        "trajectory",
        "UR controller topic the absolute targets go to",
        choices=("trajectory", "forward_position", "none"),
    ),
    ParamSpec("trajectory_topic", "scaled_joint_trajectory_controller/joint_trajectory", "JointTrajectory out"),
    ParamSpec("forward_topic", "forward_position_controller/commands", "Float64MultiArray out"),
    ParamSpec("forward_rate", 125.0, "forward_position in real time: setpoints per second streamed towards each "
              "target, the fastest joint at velocity_limit * velocity_scale (the controller takes every message "
              "as the next servo setpoint, with no limits); 0: one message per decision (lock-step always)",
              (0.0, 1000.0)),
    ParamSpec("command_topic", "klsac/policy/command", "klsac_interfaces/JointIncrement out"),
    ParamSpec("dry_run", False, "compute and log, send nothing to the robot", read_only=False),
    ParamSpec(
        "managed",
        False,
        "a ROS 2 managed (lifecycle) node: starts unconfigured and sends nothing; configure loads the "
        "checkpoint and subscribes, activate arms, deactivate disarms (<node>/change_state); ~/arm is "
        "refused. false: load and subscribe at start, arm with dry_run:=false or ~/arm",
    ),
    # safety
    ParamSpec("max_joint_step", math.nan, "rad per action unit and per-step clamp (NaN: env config)"),
    ParamSpec("velocity_limit", math.pi, "joint velocity limit [rad/s] for time_from_start and the forward "
              "stream", (1e-3, 10.0)),
    ParamSpec("velocity_scale", 1.0, "fraction of velocity_limit a trajectory or the forward stream may use",
              (0.01, 1.0)),
    ParamSpec("min_trajectory_duration", 0.0, "lower bound of time_from_start [s]", (0.0, 60.0)),
    ParamSpec("workspace_min", [-1.0, -1.0, -0.05], "gripper-centre box lower corner in base_link [m]"),
    ParamSpec("workspace_max", [1.0, 1.0, 1.2], "gripper-centre box upper corner in base_link [m]"),
    ParamSpec("log_throttle", 5.0, "repeat a warning at most this often [s]", (0.0, 3600.0)),
)


#: ``command_interface`` -> the UR driver controller that executes it (its
#: ``initial_joint_controller`` launch argument): commands to a controller that is not
#: active are dropped by the driver without a word.
UR_CONTROLLERS = {
    "trajectory": "scaled_joint_trajectory_controller",
    "forward_position": "forward_position_controller",
}


def initial_joint_controller(command_interface: str) -> str:
    """The UR driver's ``initial_joint_controller`` for ``command_interface``.

    Raises:
        ValueError: not a command interface that drives a controller.
    """
    try:
        return UR_CONTROLLERS[command_interface]
    except KeyError:
        raise ValueError(f"command_interface: {command_interface!r} drives no UR controller "
                         f"(one of {', '.join(UR_CONTROLLERS)})") from None
