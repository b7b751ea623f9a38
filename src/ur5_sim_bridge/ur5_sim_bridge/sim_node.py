"""``ros2 run ur5_sim_bridge sim_node``: the pybullet UR5 + RG2 + D435i behind ROS topics.

The node wraps :class:`ur5_sim_bridge.envs.UR5GraspEnv` and speaks the interfaces of the
Universal Robots ROS 2 driver and of realsense-ros, so that a client written for the real
cell works unchanged. The names are relative (:data:`TOPICS`): at the root namespace they
are the ones below; under ``__ns:=/w0`` (a training worker) they all move to ``/w0/...``:

==================================================  ==========================================
published                                           type / notes
==================================================  ==========================================
``/joint_states``                                   sensor_msgs/JointState, UR joint names
``/tcp_pose_broadcaster/pose``                      geometry_msgs/PoseStamped, tool0 in ``base``
``/speed_scaling_state_broadcaster/speed_scaling``  std_msgs/Float64 [%], param ``speed_scaling`` (100)
``/io_and_status_controller/robot_program_running``  std_msgs/Bool (latched), param ``program_running``
``/io_and_status_controller/io_states``             ur_msgs/IOStates, every ``io_states_period`` and on set_io
``/camera/camera/color/image_raw``                  sensor_msgs/Image rgb8
``/camera/camera/color/camera_info``                sensor_msgs/CameraInfo
``/camera/camera/aligned_depth_to_color/image_raw`` sensor_msgs/Image 16UC1 [mm]
``/camera/camera/aligned_depth_to_color/camera_info`` sensor_msgs/CameraInfo (same K)
``/klsac/task/target_pose``                         geometry_msgs/PoseStamped, base_link
``/klsac/task/obstacles``                           geometry_msgs/PoseArray, base_link (0 or 2)
``/klsac/task/status``                              klsac_interfaces/TaskStatus
``/klsac/sim/object_pose``                          geometry_msgs/PoseStamped, ground truth
``/clock``                                          rosgraph_msgs/Clock (``publish_clock``)
``/robot_description``                              std_msgs/String (latched): the simulator's URDF
``/tf``                                             tf2_msgs/TFMessage, every state (``publish_tf``)
``/tf_static``                                      tf2_msgs/TFMessage (latched, ``publish_tf``)
==================================================  ==========================================

Subscribed: ``/forward_position_controller/commands`` (std_msgs/Float64MultiArray,
absolute positions in UR order; other lengths are dropped with a warning) and
``/scaled_joint_trajectory_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory,
joints by name). Services: ``/klsac/sim/reset`` (klsac_interfaces/srv/ResetEpisode, seeded)
and ``/io_and_status_controller/set_io`` (ur_msgs/srv/SetIO, as the UR driver's
io_and_status_controller: ``fun`` FUN_SET_DIGITAL_OUT with ``pin`` 0-17 (16-17 are the tool
outputs), FUN_SET_ANALOG_OUT, FUN_SET_TOOL_VOLTAGE; anything else is answered
``success: false`` and the node keeps serving; rules in :mod:`ur5_sim_bridge.ur_io`).

Gripper
-------
* ``gripper_mode:=auto`` (default): the env closes the gripper by itself within
  ``grasp_radius`` of the cube and opens it at the target (the paper's tasks); set_io only
  sets outputs.
* ``gripper_mode:=io``: the gripper closes and opens only when set_io sets the output
  ``gripper_io_fun`` / ``gripper_io_pin`` (default FUN_SET_DIGITAL_OUT, 16 =
  PIN_TOOL_DOUT0): to ``gripper_close_state`` (default 1.0, high) closes, any other state
  opens (``UR5GraspEnv.command_gripper``, ``EnvConfig.gripper_control: external``; this
  parameter decides it whatever ``env_config`` says). The state after the call is published
  at once (same stamp). A reset opens the gripper and sets the output to its open state.

tf
--
As ``robot_state_publisher`` would from ``/robot_description`` and ``/joint_states``
(:mod:`ur5_sim_bridge.robot_tf`): the six arm joints and the two finger joints
(``UR5GraspEnv.finger_positions``; not in ``/joint_states``, which lists the UR driver's six
joints only) on ``/tf`` with each state's stamp, the URDF's fixed joints (``base_link ->
base``, ``wrist_3_link -> flange -> tool0``, ``tool0 -> tcp``, the gripper body) on
``/tf_static``. Also on ``/tf_static``: the simulated D435i as realsense-ros names its frames
(``<camera_frame_prefix>_link -> _color_frame -> _color_optical_frame`` below
``base_link``, at ``UR5GraspEnv.camera_pose()``); on ``/tf`` with each state: the
ground-truth cube (``cube_frame``) and the target (``target_frame``). The URDF's meshes are
``file://`` URIs of this machine's example-robot-data (``mesh_uri:=package`` keeps the
``package://example-robot-data`` URIs, for a ROS install with that package).
In a graph where ``object_localizer`` publishes the calibrated
``camera_color_optical_frame`` (the ``sim*`` profiles), ``camera_frame_prefix`` is
``sim_camera``: a frame has one parent in tf, and the images' frame is the calibrated one,
as on a cell.

Every message of one control step carries the same header stamp: the simulated time,
``steps * control_period`` (``/clock`` publishes it). ``/joint_states`` goes out last.

Domain randomisation
--------------------
``randomization:=cell`` (or a YAML file with a ``randomization:`` mapping; default off)
perturbs each episode as :class:`ur5_sim_bridge.envs.randomization.RandomizedEnv` does
in-process, drawn from the reset seed by the same function (``draw_episode``): the same
seed gives the same cube mass, friction and size, table height, actuation latency and joint
calibration offset in both. The offset is the driver's: ``/joint_states``, the TCP pose and
``/tf`` report the true joints plus the offset, and commands are read in that frame (the arm
executes ``command - offset``). A camera pose error (``preset cell_camera``) moves the camera
the frames are rendered from, while ``/tf_static`` keeps the believed pose. The cube-position
noise and bias are not applied here: over topics the observed cube comes from the localiser
on the rendered frames, whose error is the real one of that pipeline;
``/klsac/sim/object_pose`` and the task status stay the truth.

Modes
-----
* ``lockstep:=true`` (default): each accepted command advances exactly one control step
  (``env.set_joint_targets``) and publishes the new state; a trajectory goal moves towards
  its last point (a trajectory whose non-zero header stamp is older than the current state
  is stale and dropped). While idle, the current state is re-sent every
  ``republish_period`` seconds (same stamp) so late subscribers and the perception's
  calibration get it.
* ``lockstep:=false``: a timer runs control steps at ``control_rate`` towards the latest
  forward command or along the latest trajectory (linear interpolation in sim time).
  Until the first command after a reset the arm rests and no step is taken.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from klsac_common.geometry import quaternion_to_rotation
from klsac_common.node_main import run_node
from klsac_common.params import ParamSpec, declare_parameters
from klsac_interfaces.msg import TaskStatus
from klsac_interfaces.srv import ResetEpisode
from tf2_msgs.msg import TFMessage
from ur5_sim_bridge.conversions import (
    COLOR_FRAME,
    CommandError,
    TrajectoryPoint,
    camera_info_msg,
    depth_mm_image_msg,
    diagnostics_msg,
    forward_command_positions,
    interpolate_trajectory,
    io_states_msg,
    joint_state_msg,
    matrix_to_pose,
    ns_to_time,
    pose_array_msg,
    pose_msg,
    record_writer_qos,
    rgb_image_msg,
    stamp_to_ns,
    trajectory_points,
    transform_msg,
)
from ur5_sim_bridge.envs import UR5GraspEnv
from ur5_sim_bridge.envs.config import EnvConfig, load_env_config
from ur5_sim_bridge.envs.kinematics import JOINT_NAMES, fk_dh
from ur5_sim_bridge.envs.randomization import draw_episode, episode_rng, load_randomization
from ur5_sim_bridge.ratelimit import RateLimiter
from ur5_sim_bridge.robot_tf import (
    camera_transforms,
    fixed_transforms,
    moving_transforms,
    parse_joints,
    robot_description,
)
from ur5_sim_bridge.ur_io import (
    FUN_SET_DIGITAL_OUT,
    PIN_TOOL_DOUT0,
    GripperIO,
    IOBank,
    IORequestError,
    output_name,
)
from ur_msgs.msg import Analog, Digital, IOStates
from ur_msgs.srv import SetIO

__all__ = ["SIM_PARAMETERS", "TOPICS", "SimNode", "main"]

#: Topic and service names (documented in the module docstring and the README).
#: real time: at most this many queued messages per command topic taken before a control tick
_MAX_TAKEN_PER_TICK = 100

TOPICS = {
    "joint_states": "joint_states",
    "tcp_pose": "tcp_pose_broadcaster/pose",
    "speed_scaling": "speed_scaling_state_broadcaster/speed_scaling",
    "program_running": "io_and_status_controller/robot_program_running",
    "forward": "forward_position_controller/commands",
    "trajectory": "scaled_joint_trajectory_controller/joint_trajectory",
    "color": "camera/camera/color/image_raw",
    "color_info": "camera/camera/color/camera_info",
    "depth": "camera/camera/aligned_depth_to_color/image_raw",
    "depth_info": "camera/camera/aligned_depth_to_color/camera_info",
    "target": "klsac/task/target_pose",
    "obstacles": "klsac/task/obstacles",
    "status": "klsac/task/status",
    "object_gt": "klsac/sim/object_pose",
    "reset": "klsac/sim/reset",
    "clock": "clock",
    "set_io": "io_and_status_controller/set_io",
    "io_states": "io_and_status_controller/io_states",
    "robot_description": "robot_description",
    "tf": "tf",
    "tf_static": "tf_static",
}

SIM_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("env_config", "", "EnvConfig YAML ('' = defaults)"),
    ParamSpec("obstacles", False, "obstacle task (21-D state) instead of plain grasping"),
    ParamSpec("randomization", "", "domain randomisation: '' or 'none' (off), 'cell', 'cell_camera', or a YAML file with a "
              "'randomization:' mapping (ur5_sim_bridge.envs.randomization; drawn per reset from its seed)"),
    ParamSpec("seed", 0, "seed of the first episode (reset at start-up)", (0, 2**31 - 1)),
    ParamSpec("lockstep", True, "advance one control step per command; false: real time"),
    ParamSpec("control_rate", 0.0, "real time: control steps per second (0: 1 / env control period)", (0.0, 1000.0)),
    ParamSpec("republish_period", 0.5, "lockstep: re-send the current state when idle this long [s]", (0.01, 60.0)),
    ParamSpec("publish_clock", True, "publish /clock (sim time advances one control period per step)"),
    ParamSpec("publish_camera", True, "render and publish the simulated D435i"),
    ParamSpec("camera_period", 0.2, "real time: seconds between camera frames", (0.001, 60.0)),
    ParamSpec("camera_every", 1, "lockstep: publish a camera frame every n steps (and on reset)", (1, 1000)),
    ParamSpec("camera_width", 0, "rendered image width [px] (0: env config)", (0, 4096)),
    ParamSpec("camera_height", 0, "rendered image height [px] (0: env config)", (0, 4096)),
    ParamSpec(
        "end_episodes",
        True,
        "ignore commands once an episode terminated/truncated, until the next reset "
        "(false: keep executing them; the status still reports the flags)",
    ),
    ParamSpec("auto_reset", False, "start the next episode (seed + 1) by itself when one ends"),
    ParamSpec("diagnostics_period", 1.0, "seconds between /diagnostics messages (wall clock)", (0.05, 60.0)),
    ParamSpec("program_running", True, "what the driver's robot_program_running reports (latched); settable "
              "at runtime, as the pendant's play / stop", read_only=False),
    ParamSpec("speed_scaling", 100.0, "what the driver's speed_scaling reports [%]; settable at runtime, as "
              "the pendant's speed slider (the simulation itself is not slowed)", (0.0, 100.0), read_only=False),
    ParamSpec("reset_rate_limit", 20.0, "reset service calls admitted per second (burst: twice that); more "
              "are refused (success false): anyone on the DDS domain can call it", (0.1, 10000.0)),
    ParamSpec("log_throttle", 5.0, "repeat a warning at most this often [s]", (0.0, 3600.0)),
    ParamSpec("gripper_mode", "auto", "auto: the env closes/opens the gripper by itself (grasp_radius, "
              "success_tolerance); io: only set_io on the gripper output does", choices=("auto", "io")),
    ParamSpec("gripper_io_fun", FUN_SET_DIGITAL_OUT, "SetIO fun of the gripper output (1 FUN_SET_DIGITAL_OUT, "
              "3 FUN_SET_ANALOG_OUT)", (1, 3)),
    ParamSpec("gripper_io_pin", PIN_TOOL_DOUT0, "SetIO pin of the gripper output (16 = PIN_TOOL_DOUT0, the tool "
              "connector's digital output 0)", (0, 17)),
    ParamSpec("gripper_close_state", 1.0, "SetIO state of the gripper output that closes the gripper (other "
              "states open it)"),
    ParamSpec("io_states_period", 0.1, "seconds between io_states messages (wall clock; also sent on every "
              "accepted set_io)", (0.01, 60.0)),
    ParamSpec("publish_tf", True, "publish /tf (links on every state, the cube, the target) and /tf_static "
              "(fixed joints, the camera)"),
    ParamSpec("mesh_uri", "file", "mesh URIs in /robot_description: file (this machine's example-robot-data) "
              "or package (package://example-robot-data/...)", choices=("file", "package")),
    ParamSpec("camera_frame_prefix", "camera", "the simulated camera's tf frames <prefix>_link, "
              "<prefix>_color_frame, <prefix>_color_optical_frame (realsense-ros' camera_name); '' = none"),
    ParamSpec("cube_frame", "klsac_sim_cube", "tf frame of the ground-truth cube ('' = none)"),
    ParamSpec("target_frame", "klsac_target", "tf frame of the task target ('' = none)"),
    ParamSpec("set_io_rate_limit", 20.0, "set_io calls admitted per second (burst: twice that); more are "
              "refused (success false)", (0.1, 10000.0)),
)


class SimNode(Node):
    """The simulated UR5 cell (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("sim_node", **kwargs)
        p = declare_parameters(self, SIM_PARAMETERS)
        rate = float(p["reset_rate_limit"])
        self._reset_limit = RateLimiter(rate, burst=max(1, int(2 * rate)))
        self._p = p
        cfg = load_env_config(p["env_config"]) if p["env_config"] else EnvConfig()
        self._gripper_io = GripperIO(int(p["gripper_io_fun"]), int(p["gripper_io_pin"]), float(p["gripper_close_state"]))
        self._io_mode = p["gripper_mode"] == "io"
        cfg = cfg.replace(gripper_control="external" if self._io_mode else "auto")
        self._io = IOBank()
        rate = float(p["set_io_rate_limit"])
        self._io_limit = RateLimiter(rate, burst=max(1, int(2 * rate)))
        self.set_io_calls = 0
        self.set_io_refused = 0
        self.env = UR5GraspEnv(cfg, obstacles=bool(p["obstacles"]))
        self.cfg = cfg
        # domain randomisation (issue 17): the world's physics, the latency and the joint
        # calibration offset; the cube-position noise and bias are the perception's to make
        try:
            rnd = load_randomization(str(p["randomization"]))
        except (ValueError, TypeError, OSError) as err:
            raise ValueError(f"sim_node parameter 'randomization': {err}") from err
        if rnd.object_position_noise or rnd.object_position_bias:
            self.get_logger().info(
                "randomization: object_position_noise / object_position_bias are not applied by sim_node "
                "(the object localiser on the rendered frames makes the observed cube's error)")
        self.randomization = rnd.without_object_observation()
        self._rnd_rng = np.random.default_rng()
        self._joint_offset = np.zeros(6)
        self.episode_draw: dict[str, Any] = {}
        self._lockstep = bool(p["lockstep"])
        self._throttle = float(p["log_throttle"])
        self._period_ns = int(round(cfg.control_period * 1e9))
        self._sim_ns = 0
        self._seed = int(p["seed"])
        self._episode = 0
        self._episode_over = False
        self._terminated = False
        self._truncated = False
        self._reward = 0.0
        self._return = 0.0
        self._info: dict[str, Any] = {}
        self._hold: np.ndarray | None = None
        self._trajectory: tuple[int, np.ndarray, list[TrajectoryPoint]] | None = None
        self._last_publish = time.monotonic()
        self._width = int(p["camera_width"]) or cfg.camera_width
        self._height = int(p["camera_height"]) or cfg.camera_height
        self.steps_total = 0
        self.commands_rejected = 0
        # issue 16 #8: real time executes the newest command at each control tick; one that a
        # newer one replaced before its tick is counted, and so is a message the middleware
        # reports lost (the depth-10 queues dropped nothing silently)
        self.commands_superseded = 0
        self.commands_lost = 0
        self._unexecuted = False

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        images = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._js_pub = self.create_publisher(JointState, TOPICS["joint_states"], reliable)
        self._tcp_pub = self.create_publisher(PoseStamped, TOPICS["tcp_pose"], reliable)
        self._speed_pub = self.create_publisher(Float64, TOPICS["speed_scaling"], latched)
        self._target_pub = self.create_publisher(PoseStamped, TOPICS["target"], reliable)
        self._obstacles_pub = self.create_publisher(PoseArray, TOPICS["obstacles"], reliable)
        self._status_pub = self.create_publisher(TaskStatus, TOPICS["status"], record_writer_qos())
        self._gt_pub = self.create_publisher(PoseStamped, TOPICS["object_gt"], reliable)
        self._clock_pub = self.create_publisher(Clock, TOPICS["clock"], 10) if p["publish_clock"] else None
        self._camera = bool(p["publish_camera"])
        if self._camera:
            self._color_pub = self.create_publisher(Image, TOPICS["color"], images)
            self._depth_pub = self.create_publisher(Image, TOPICS["depth"], images)
            self._color_info_pub = self.create_publisher(CameraInfo, TOPICS["color_info"], images)
            self._depth_info_pub = self.create_publisher(CameraInfo, TOPICS["depth_info"], images)
        lost = SubscriptionEventCallbacks(message_lost=self._on_message_lost)
        self._command_subs = (
            (self.create_subscription(Float64MultiArray, TOPICS["forward"], self._on_forward, reliable,
                                      event_callbacks=lost), self._on_forward),
            (self.create_subscription(JointTrajectory, TOPICS["trajectory"], self._on_trajectory, reliable,
                                      event_callbacks=lost), self._on_trajectory),
        )
        self.create_service(ResetEpisode, TOPICS["reset"], self._on_reset)
        self._io_pub = self.create_publisher(IOStates, TOPICS["io_states"], reliable)
        self.create_service(SetIO, TOPICS["set_io"], self._on_set_io)
        self.create_timer(float(p["io_states_period"]), self._publish_io_states)
        self._running_pub = self.create_publisher(Bool, TOPICS["program_running"], latched)
        self._description = robot_description(str(p["mesh_uri"]))
        self._joints = parse_joints(self._description)
        self.create_publisher(String, TOPICS["robot_description"], latched).publish(String(data=self._description))
        self._tf_pub: Any = None
        self._tf_static_pub: Any = None
        if p["publish_tf"]:
            # the QoS of tf2_ros' TransformBroadcaster and StaticTransformBroadcaster
            self._tf_pub = self.create_publisher(TFMessage, TOPICS["tf"], QoSProfile(depth=100))
            self._tf_static_pub = self.create_publisher(TFMessage, TOPICS["tf_static"], latched)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics)
        self._publish_driver_state(bool(p["program_running"]), float(p["speed_scaling"]))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        if self._lockstep:
            self.create_timer(min(0.1, float(p["republish_period"]) / 2), self._on_idle_timer)
        else:
            rate = float(p["control_rate"]) or 1.0 / cfg.control_period
            self.create_timer(1.0 / rate, self._on_control_timer)
            if self._camera:
                self.create_timer(float(p["camera_period"]), self._on_camera_timer)
        self.reset_episode(self._seed)
        if self._tf_pub is not None:
            self._publish_tf_static()
        self.get_logger().info(
            f"sim_node: {'obstacles' if self.env.obstacles else 'grasp'} task, "
            f"{'lock-step' if self._lockstep else f'real time at {1.0 / self._control_period():.1f} Hz'}, "
            f"control period {cfg.control_period * 1e3:.1f} ms, camera "
            f"{f'{self._width}x{self._height}' if self._camera else 'off'}, gripper "
            + (f"on set_io {output_name(self._gripper_io.fun, self._gripper_io.pin)} (close at state "
               f"{self._gripper_io.close_state:g})" if self._io_mode else "automatic")
        )

    def _control_period(self) -> float:
        return 1.0 / (float(self._p["control_rate"]) or 1.0 / self.cfg.control_period)

    # -- episode ---------------------------------------------------------------------------
    def reset_episode(self, seed: int) -> int:
        """Reset the env (seed >= 0 reseeds, and under ``randomization`` draws the episode's
        perturbation from that seed as ``RandomizedEnv`` does) and publish the first state;
        returns its stamp [ns]."""
        rnd = self.randomization
        if rnd.enabled:
            if seed >= 0:
                self._rnd_rng = episode_rng(int(seed))
            draw = draw_episode(rnd, self.cfg, self._rnd_rng)
            self.env.set_episode_physics(draw.physics if rnd.physics else None)
            self._joint_offset = draw.joint_offset
            self.episode_draw = draw.to_dict()
            d = draw.physics
            self.get_logger().info(
                f"randomization, seed {seed}: cube mass {d.object_mass:.3f} kg, friction {d.object_friction:.3f}, "
                f"size {d.object_size * 1e3:.1f} mm, table {d.table_height_offset * 1e3:+.1f} mm, latency "
                f"{d.latency_substeps} substeps, joint offset {np.round(draw.joint_offset, 4).tolist()} rad")
        self.env.reset(seed=int(seed) if seed >= 0 else None)
        self._seed = int(seed)
        self._episode += 1
        self._episode_over = False
        self._terminated = self._truncated = False
        self._reward = 0.0
        self._return = 0.0
        self._info = {}
        self._hold = None
        self._trajectory = None
        if self._io_mode:  # the reset opened the gripper: its output says so
            gio = self._gripper_io
            self._io.apply(gio.fun, gio.pin, gio.open_state)
        self._sim_ns += self._period_ns
        self._publish_state(camera=self._camera)
        return self._sim_ns

    def _on_reset(self, request: ResetEpisode.Request, response: ResetEpisode.Response) -> ResetEpisode.Response:
        if not self._reset_limit.allow():
            response.success = False
            response.message = f"rate limited ({self._reset_limit.rate:g} resets/s; {self._reset_limit.refused} refused)"
            self.get_logger().warning(response.message, throttle_duration_sec=self._throttle)
            return response
        try:
            stamp_ns = self.reset_episode(int(request.seed))
        except Exception as err:  # noqa: BLE001 - report, keep serving
            response.success = False
            response.message = f"reset failed: {err!r}"
            self.get_logger().error(response.message)
            return response
        response.success = True
        response.message = f"episode {self._episode} seed {request.seed}"
        response.episode = self._episode
        response.stamp = ns_to_time(stamp_ns)
        return response

    def _on_set_io(self, request: SetIO.Request, response: SetIO.Response) -> SetIO.Response:
        """The io_and_status_controller's set_io: set an output; in ``gripper_mode io`` the
        gripper output closes or opens the simulated gripper."""
        response.success = False
        if not self._io_limit.allow():
            self.set_io_refused += 1
            self.get_logger().warning(f"set_io refused: rate limited ({self._io_limit.rate:g} calls/s)",
                                      throttle_duration_sec=self._throttle)
            return response
        fun, pin, state = int(request.fun), int(request.pin), float(request.state)
        try:
            self._io.apply(fun, pin, state)
        except IORequestError as err:
            self.set_io_refused += 1
            self.get_logger().warning(f"set_io refused: {err}", throttle_duration_sec=self._throttle)
            return response
        close = self._gripper_io.decode(fun, pin, state)
        text = f"set_io: {output_name(fun, pin)} = {state:g}"
        if close is not None and self._io_mode:
            try:
                grasped = self.env.command_gripper(close)
            except Exception as err:  # noqa: BLE001 - report, keep serving
                self.set_io_refused += 1
                self.get_logger().error(f"{text}: gripper command failed ({err!r})")
                return response
            text += f" -> gripper {'closed' if close else 'open'}, cube {'grasped' if grasped else 'not grasped'}"
            self._publish_state(camera=False)
        self.set_io_calls += 1
        self.get_logger().info(text)
        self._publish_io_states()
        response.success = True
        return response

    def _publish_tf_static(self) -> None:
        """Every static frame in one latched message (a late subscriber gets only the last one)."""
        stamp = ns_to_time(self._sim_ns)
        static = fixed_transforms(self._joints)
        if self._p["camera_frame_prefix"]:
            static += camera_transforms(self.env.camera_pose(), str(self._p["camera_frame_prefix"]))
        self._tf_static_pub.publish(TFMessage(transforms=[transform_msg(a, b, t, stamp) for a, b, t in static]))

    def _publish_tf(self, stamp: Any, q: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray,
                    target: np.ndarray) -> None:
        assert self._tf_pub is not None
        positions = dict(zip(JOINT_NAMES, (float(v) for v in q)))
        positions.update(self.env.finger_positions())
        msgs = [transform_msg(a, b, t, stamp) for a, b, t in moving_transforms(self._joints, positions)]
        if self._p["cube_frame"]:
            cube = np.eye(4)
            cube[:3, :3], cube[:3, 3] = quaternion_to_rotation(obj_quat), obj_pos
            msgs.append(transform_msg("base_link", str(self._p["cube_frame"]), cube, stamp))
        if self._p["target_frame"]:
            goal = np.eye(4)
            goal[:3, 3] = target
            msgs.append(transform_msg("base_link", str(self._p["target_frame"]), goal, stamp))
        self._tf_pub.publish(TFMessage(transforms=msgs))

    def _publish_io_states(self) -> None:
        self._io_pub.publish(io_states_msg(IOStates, Digital, Analog, self._io.digital_out, self._io.analog_out))

    def diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        """``(level, message, values)`` of ``/diagnostics``."""
        values: dict[str, Any] = {
            "episode": self._episode, "steps_total": self.steps_total, "commands_rejected": self.commands_rejected,
            "resets_refused": self._reset_limit.refused, "program_running": self._program_running,
            "speed_scaling": self._speed_scaling, "lockstep": self._lockstep, "episode_over": self._episode_over,
            "sim_time_s": self._sim_ns * 1e-9, "gripper_mode": self._p["gripper_mode"],
            "gripper_closed": self.env.gripper_closed, "set_io_calls": self.set_io_calls,
            "set_io_refused": self.set_io_refused, "commands_superseded": self.commands_superseded,
            "commands_lost": self.commands_lost, "randomization": str(self._p["randomization"]) or "none",
        }
        if not self._program_running:
            return 1, "robot program stopped: commands are dropped", values
        return 0, "running", values

    def _publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics()
        self._diag_pub.publish(diagnostics_msg(DiagnosticArray, DiagnosticStatus, KeyValue, "sim_node: simulated UR5",
                                               "ur5_sim", values, level, message, ns_to_time(self._sim_ns)))

    def _publish_driver_state(self, running: bool, scaling: float) -> None:
        self._program_running, self._speed_scaling = running, scaling
        self._running_pub.publish(Bool(data=running))
        self._speed_pub.publish(Float64(data=scaling))

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        running, scaling = self._program_running, self._speed_scaling
        for param in params:
            if param.name == "program_running":
                running = bool(param.value)
            elif param.name == "speed_scaling":
                scaling = float(param.value)
        if (running, scaling) != (self._program_running, self._speed_scaling):
            self.get_logger().info(f"driver state: program_running {running}, speed_scaling {scaling:g} %")
            self._publish_driver_state(running, scaling)
        return SetParametersResult(successful=True)

    # -- commands --------------------------------------------------------------------------
    def _reject(self, text: str) -> None:
        self.commands_rejected += 1
        self.get_logger().warning(f"command dropped: {text}", throttle_duration_sec=self._throttle)

    def _on_message_lost(self, info: Any) -> None:
        self.commands_lost += int(info.total_count_change)
        self.get_logger().warning(f"{info.total_count_change} command message(s) lost by the middleware",
                                  throttle_duration_sec=self._throttle)

    def _received(self) -> None:
        """Real time: a command arrived; count the one it replaces if that never ran."""
        if self._unexecuted:
            self.commands_superseded += 1
        self._unexecuted = True

    def _on_forward(self, msg: Float64MultiArray) -> None:
        if not self._program_running:  # as the driver: no External Control program, no motion
            self._reject(f"{TOPICS['forward']}: robot program not running")
            return
        try:
            q = forward_command_positions(msg.data)
        except CommandError as err:
            self._reject(f"{TOPICS['forward']}: {err}")
            return
        except Exception as err:  # noqa: BLE001 - malformed message must not kill the node
            self._reject(f"{TOPICS['forward']}: {err!r}")
            return
        if self._lockstep:
            self._step_guarded(q, TOPICS["forward"])
        else:
            self._received()
            self._hold, self._trajectory = q, None

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if not self._program_running:
            self._reject(f"{TOPICS['trajectory']}: robot program not running")
            return
        try:
            points = trajectory_points(msg)
        except CommandError as err:
            self._reject(f"{TOPICS['trajectory']}: {err}")
            return
        except Exception as err:  # noqa: BLE001
            self._reject(f"{TOPICS['trajectory']}: {err!r}")
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if self._lockstep:
            if 0 < stamp_ns < self._sim_ns:
                self._reject(f"stale trajectory (stamp {stamp_ns} ns < state {self._sim_ns} ns)")
                return
            self._step_guarded(points[-1].positions, TOPICS["trajectory"])
        else:
            self._received()
            start = stamp_ns if stamp_ns > 0 else self._sim_ns
            q_now = self._hold if self._hold is not None else self.measured_joint_positions()
            self._trajectory = (start, np.array(q_now), points)
            self._hold = None

    def _step_guarded(self, q_target: np.ndarray, source: str) -> None:
        """:meth:`_step_once`, a failure of which drops the command (logged, counted) and
        keeps the node serving: no input may kill the simulator."""
        try:
            self._step_once(q_target)
        except Exception as err:  # noqa: BLE001 - report, keep serving
            self._reject(f"{source}: step failed ({err!r})")

    def _step_once(self, q_target: np.ndarray) -> None:
        if self._episode_over and self._p["end_episodes"]:
            self._reject(f"episode {self._episode} is over: call {TOPICS['reset']}")
            return
        # commands are in the measured joints' frame (what /joint_states said): under a
        # calibration offset the arm executes them on its true joints
        _, reward, terminated, truncated, info = self.env.set_joint_targets(np.asarray(q_target) - self._joint_offset)
        self.steps_total += 1
        self._sim_ns += self._period_ns
        self._reward = float(reward)
        self._return += float(reward)
        self._terminated = self._terminated or bool(terminated)
        self._truncated = self._truncated or bool(truncated)
        self._info = info
        self._episode_over = self._terminated or self._truncated
        camera = self._camera and (self.env.task_state().steps % int(self._p["camera_every"]) == 0)
        self._publish_state(camera=camera or (self._camera and self._episode_over))
        if self._episode_over and self._p["auto_reset"]:
            self.reset_episode(self._seed + 1 if self._seed >= 0 else -1)

    # -- timers ----------------------------------------------------------------------------
    def _on_idle_timer(self) -> None:
        if time.monotonic() - self._last_publish >= float(self._p["republish_period"]):
            self._publish_state(camera=self._camera)

    def _stand(self) -> None:
        """Real time, no step this tick: the arm stands, the clock goes on. The driver's
        ``/joint_states`` carry a fresh stamp every cycle whether the arm moves or not; a
        stamp repeated at rest would read as a frozen driver (``policy_node`` answers a stamp
        once: a command dropped here, e.g. racing a program stop, would never be re-decided)."""
        self._sim_ns += self._period_ns
        self._publish_state(camera=False)

    def _take_pending_commands(self) -> None:
        """Real time: every command received before this control tick is applied before it,
        as the driver's controller applies the newest command at each cycle. rclpy's
        executor runs a ready timer before a ready subscription, so without this a command
        that arrived while sim_node was busy (a camera render, a set_io) missed its tick and
        the arm stood one tick on the old one: measured in the cell test, one policy action
        executed every 2-3 control steps instead of every step. The messages are taken
        exactly as the executor takes them (``Subscription.handle.take_message``)."""
        for sub, callback in self._command_subs:
            for _ in range(_MAX_TAKEN_PER_TICK):
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception as err:  # noqa: BLE001 - the executor will deliver it instead
                    self.get_logger().warning(f"taking pending commands failed ({err!r})",
                                              throttle_duration_sec=self._throttle)
                    break
                if taken is None:
                    break
                callback(taken[0])

    def _on_control_timer(self) -> None:
        self._take_pending_commands()
        if not self._program_running:  # the program stopped: the arm stands, the commands are gone
            self._hold = self._trajectory = None
            self._stand()
            return
        if self._trajectory is not None:
            start_ns, q0, points = self._trajectory
            t = max(0.0, (self._sim_ns + self._period_ns - start_ns) * 1e-9)
            target = interpolate_trajectory(q0, points, t)
        elif self._hold is not None:
            target = self._hold
        else:
            self._stand()  # resting: no command since the reset
            return
        if self._episode_over and self._p["end_episodes"]:
            self._stand()
            return
        self._unexecuted = False
        try:
            self._step_once(target)
        except Exception as err:  # noqa: BLE001 - the held command is bad: drop it, keep serving
            self._hold = self._trajectory = None
            self._reject(f"control step failed ({err!r}); command dropped, holding")

    def _on_camera_timer(self) -> None:
        self._publish_camera(ns_to_time(self._sim_ns))

    # -- publishing ------------------------------------------------------------------------
    def _publish_camera(self, stamp: Any) -> None:
        frame = self.env.render_rgbd(self._width, self._height)
        info = camera_info_msg(frame.K, frame.width, frame.height, stamp, COLOR_FRAME)
        self._color_info_pub.publish(info)
        self._depth_info_pub.publish(info)
        self._color_pub.publish(rgb_image_msg(frame.rgb, stamp, COLOR_FRAME))
        self._depth_pub.publish(depth_mm_image_msg(frame.depth_mm, stamp, COLOR_FRAME))

    def _publish_state(self, camera: bool) -> None:
        """Publish everything of the current step with one stamp (/joint_states last)."""
        stamp = ns_to_time(self._sim_ns)
        env = self.env
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))
        state = env.task_state()
        q = self.measured_joint_positions()
        obj_pos, obj_quat = env.object_pose()
        self._target_pub.publish(pose_msg(state.target, stamp, "base_link"))
        self._obstacles_pub.publish(pose_array_msg(state.obstacles, stamp, "base_link"))
        self._gt_pub.publish(pose_msg(obj_pos, stamp, "base_link", obj_quat))
        status = TaskStatus()
        status.header.stamp = stamp
        status.header.frame_id = "base_link"
        status.episode = self._episode
        status.step = state.steps
        status.seed = self._seed
        status.grasped = state.grasped
        status.collision = state.collision
        status.success = state.success
        status.terminated = self._terminated
        status.truncated = self._truncated
        status.reward = self._reward
        status.episode_return = self._return
        g = env.gripper_centre()  # the task's truth, whatever the joints' calibration says
        status.gripper_object_distance = float(np.linalg.norm(obj_pos - g))
        status.object_target_distance = float(np.linalg.norm(obj_pos - state.target))
        self._status_pub.publish(status)
        self._tcp_pub.publish(matrix_to_pose(fk_dh(q), stamp, "base"))
        if camera:
            self._publish_camera(stamp)
        if self._tf_pub is not None:
            self._publish_tf(stamp, q, obj_pos, obj_quat, state.target)
        self._js_pub.publish(joint_state_msg(q, stamp, env.joint_velocities()))
        self._last_publish = time.monotonic()

    def measured_joint_positions(self) -> np.ndarray:
        """The joints as the driver reports them: the simulator's plus the episode's
        calibration offset (``randomization.joint_offset``; zero when off). ``/joint_states``,
        the TCP pose and ``/tf`` are computed from these, as on a cell whose kinematic model
        is off by that much; commands are read in the same frame."""
        return self.env.joint_positions() + self._joint_offset

    def destroy_node(self) -> None:
        try:
            self.env.close()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console entry point ``sim_node``."""
    run_node("sim_node", SimNode, args)

if __name__ == "__main__":
    main()
