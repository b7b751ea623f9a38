"""``ros2 run klsac_ros policy_node``: the KLSAC actor driving a UR5 over ROS topics.

Inputs (latest value each, parsed and checked on arrival; see :mod:`klsac_ros.state`):

==============================  ================================  ========================
input                           topic (parameter)                 used for
==============================  ================================  ========================
joints ``theta``                ``/joint_states`` (by name)       state, trigger
gripper centre ``g``            FK of theta, or                   state
                                ``/tcp_pose_broadcaster/pose``,
                                or ``/klsac/gripper_pose`` (the
                                gripper's marker, ``camera``)
object ``b``                    ``/klsac/object_pose`` (perception) state
                                or ``/klsac/sim/object_pose``
target ``y``                    ``/klsac/task/target_pose``       state
obstacles ``o1, o2``            ``/klsac/task/obstacles``         state (21-D task)
task status                     ``/klsac/task/status``            stop at episode end;
                                                                  the grasp (sim)
gripper output                  ``/io_and_status_controller/      the grasp on a cell
                                io_states`` (``grasp_source``)    (``held_object``)
==============================  ================================  ========================

A ``/joint_states`` message triggers a decision (``mode=realtime``: at most every
``decision_period``; ``mode=lockstep``: once per new stamp, with every simulator input
carrying the same stamp). The state ``s = [theta, g, b, y(, o1, o2)]`` is built with
``ur5_sim_bridge.envs.task.build_observation`` (the env's own code and bounds; with
``observe_last_action: true`` in ``env_config`` it ends with the increment of the node's
previous command in action units, zero at an episode start and after a state that sent
nothing, as the env's state ends with the executed one), the actor
gives ``a in [-1, 1]^6``, the increment ``a * max_joint_step`` passes the safety clamp
(:mod:`klsac_ros.safety`) and the absolute targets go to the UR controller topic chosen by
``command_interface``: ``/scaled_joint_trajectory_controller/joint_trajectory`` (one point,
``time_from_start`` within the velocity limit; default) or
``/forward_position_controller/commands``. Every decision is also published as a
``klsac_interfaces/JointIncrement`` on ``/klsac/policy/command``.

Set-point reference (``action_reference: setpoint`` in ``env_config``, as the env's): the
increment is added to the node's previous target instead of the measured joints, bounded to
twice ``max_joint_step`` around the measured joints; with ``observe_setpoint: true`` the
state's joints are that previous target and its gripper centre their forward kinematics
(the measured one with ``observe_measured_gripper: true``). The set-point restarts from the
measured joints at an episode start, after a state that sent nothing, and whenever the
measured arm is more than twice ``max_joint_step`` from it (e.g. after a jog on the
pendant). Under an actuation latency the state's joints then move by exactly what the node
sent (issue 17).

Gripper seen by the camera (``gripper_source: camera``; required by a model whose contract
sets ``observe_camera_gripper``): the state's gripper centre is the forward kinematics of the
measured joints corrected by the last sighting of the gripper's marker on
``/klsac/gripper_pose`` (a second ``object_localizer``; the point ``gripper_marker_offset`` of
the marker's pose), each sighting paired with the joint state of its stamp
(``ur5_sim_bridge.envs.task.CameraGripper``, as the env builds it); the kinematics alone until
the first sighting of an episode, and after a malformed marker message (issue 17).

Training mode (``training:=true``, lock-step against ``sim_node``): the actor's weights
come from ``trainer_node`` on ``/klsac/policy/weights`` and are swapped in between control
steps, actions are sampled, every step is published as a ``klsac_interfaces/Transition``
on ``klsac/transitions`` and episodes are reset through the sim bridge's reset service;
see :mod:`klsac_ros.training.worker`.

No command is sent when an input is missing, stale (watchdog ``input_timeout``), NaN, in an
unknown frame, when the episode is over, or with ``dry_run``. Malformed messages are logged
(throttled) and dropped. Everything in the callbacks is fast (the actor forward pass is a
small MLP on one thread); nothing waits on I/O or services.

Arming. Unmanaged (``managed: false``, default): the node loads its checkpoint and
subscribes at start; ``dry_run: false`` sends at once, ``dry_run: true`` sends nothing until
the logged, rate-limited ``~/arm`` (std_srvs/SetBool) call arms it. A parameter write can
only disarm (``dry_run := true``).

Managed mode (``managed: true``): a ROS 2 managed (lifecycle) node, driven through
``<node>/change_state`` (lifecycle_msgs/ChangeState; ``ros2 lifecycle set``), each transition
logged at WARN:

=====================  ==================================================================
transition             effect
=====================  ==================================================================
(start)                unconfigured: no checkpoint, no subscriptions, nothing sent
``configure``          loads the checkpoint, creates the subscriptions and publishers;
                       a bad checkpoint fails it (logged), the node stays unconfigured
``activate``           ARMED: commands go out (every gate above still applies;
                       ``dry_run: true``: computed, none sent)
``deactivate``         DISARMED: inputs still arrive, nothing is decided or sent
``cleanup``            releases the actor, subscriptions and publishers: unconfigured
                       (a later ``configure`` reloads the checkpoint from disk)
``shutdown``           from any state: released, finalized
=====================  ==================================================================

In managed mode ``~/arm`` refuses both requests (``success: false``, pointing to the
transitions): the lifecycle state is the only arming state. A runtime ``dry_run := true``
is still taken (disarm from anywhere) and holds until the node restarts. ``/diagnostics``
reports ``lifecycle_state``. Training mode is not managed.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import time
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import SetParametersResult
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import (
    LifecycleNode,
    LifecycleNodeMixin,
    LifecyclePublisher,
    LifecycleState,
    TransitionCallbackReturn,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from klsac_common.node_main import run_node
from klsac_common.params import declare_parameters
from klsac_core.errors import CheckpointError
from klsac_core.training import scale_action
from klsac_interfaces.msg import JointIncrement, TaskStatus
from klsac_ros.conversions import (
    forward_command_msg,
    joint_increment_msg,
    marker_pose_to_gripper,
    obstacles_from_msg,
    position_from_pose_msg,
    status_to_array,
    tool_pose_to_gripper,
    trajectory_msg,
)
from klsac_ros.gripper import GraspWait
from klsac_ros.model_env import model_env_config
from klsac_ros.params import POLICY_PARAMETERS
from klsac_ros.safety import (
    PositionStreamer,
    SafetyLimits,
    StateOutsideLimitsError,
    clamp_increment,
    trajectory_duration,
)
from klsac_ros.state import CameraGripper, HeldObject, InputCache, InputRule, Pairing, pair_inputs
from klsac_ros.training.conversions import diagnostics_msg
from ur5_sim_bridge.conversions import (
    JOINT_NAMES,
    io_states_outputs,
    joint_positions_by_name,
    ns_to_time,
    record_writer_qos,
    stamp_to_ns,
)
from ur5_sim_bridge.envs.config import EnvConfig, load_env_config, state_contract
from ur5_sim_bridge.envs.kinematics import (
    JOINT_LOWER,
    JOINT_UPPER,
    TCP_OFFSET,
    gripper_centre,
    gripper_centre_in_marker,
)
from ur5_sim_bridge.envs.task import (
    OBS_DIM,
    OBS_DIM_OBSTACLES,
    build_observation,
    observation_bounds,
    state_arm,
)
from ur5_sim_bridge.ratelimit import RateLimiter
from ur5_sim_bridge.ur_io import GripperIO
from ur_msgs.msg import IOStates

__all__ = ["PolicyNode", "load_policy", "main"]

#: gripper_source camera: a marker sighting pairs with the joint state nearest its stamp
#: within this (a UR driver publishes /joint_states at 125-500 Hz; lock-step: the same stamp)
_CAMERA_GRIPPER_TOLERANCE_NS = 20_000_000
_INPUTS = ("joints", "gripper", "object", "target", "obstacles", "status", "io_states")


def load_policy(checkpoint: str, seed: int = 0, signing_key_file: str = "") -> Any:
    """Load the KLSAC actor (``klsac_core.policy.ActorPolicy``) from a checkpoint directory;
    with ``signing_key_file`` only a checkpoint signed with that key (``klsac sign``).

    Raises:
        CheckpointError: missing, corrupted, or unsigned / wrongly signed with a key.
    """
    from klsac_core.checkpoint import load_signing_key
    from klsac_core.policy import ActorPolicy

    key = load_signing_key(signing_key_file) if signing_key_file else None
    return ActorPolicy.from_checkpoint(checkpoint, seed=seed, key=key)


def _policy_obs_dim(policy: Any) -> int | None:
    for attr in ("obs_dim", "observation_dim"):
        value = getattr(policy, attr, None)
        if isinstance(value, int):
            return value
    return None


class PolicyNode(LifecycleNode):
    """KLSAC policy over the UR driver's topics (see the module docstring).

    With ``managed:=false`` (default) the node loads its checkpoint and subscribes in the
    constructor; with ``managed:=true`` it is a ROS 2 managed (lifecycle) node that starts
    unconfigured and does both in ``configure`` (see "Managed mode" in the module docstring).

    Args:
        policy: an object with ``predict(obs, deterministic=...) -> action``; None loads
            the ``checkpoint`` parameter.
    """

    def __init__(self, policy: Any | None = None, **kwargs: Any) -> None:
        # LifecycleNode.__init__ is Node.__init__ + LifecycleNodeMixin.__init__, split here:
        # whether the node is managed is its own parameter. Unmanaged, the lifecycle state
        # machine is not made at all (rcl would create its ~/transition_event publisher even
        # without the services): the node's graph is the plain node's (the SROS2 policy's),
        # and it advertises no lifecycle it would not honour.
        Node.__init__(self, "policy_node", **kwargs)
        p = declare_parameters(self, POLICY_PARAMETERS)
        self._managed = bool(p["managed"])
        if self._managed:
            LifecycleNodeMixin.__init__(self)
            self._refuse_invalid_transitions()
        self._p = p
        self._log = self.get_logger()
        self._throttle = float(p["log_throttle"])
        self._dry_run = bool(p["dry_run"])
        cfg = load_env_config(p["env_config"]) if p["env_config"] else EnvConfig()
        self.cfg = cfg

        import torch

        torch.set_num_threads(int(p["torch_threads"]))
        self._set_priority(int(p["sched_priority"]))
        from klsac_ros.training.worker import TRAINING_PARAMETERS, wait_for_first_weights

        tp = declare_parameters(self, TRAINING_PARAMETERS)
        self._training: Any = None
        holder = None
        if tp["training"]:
            if p["mode"] != "lockstep" or not p["use_status"]:
                raise ValueError("training mode needs mode:=lockstep and use_status:=true (sim_node in lock-step)")
            if self._managed:
                raise ValueError("training mode is not a managed node (managed:=false)")
            from klsac_ros.training.acting import SamplingPolicy

            holder = wait_for_first_weights(self, float(tp["weights_wait"]))
            policy = SamplingPolicy(holder)
        self._given_policy = policy
        if policy is None and not self._managed:
            policy = self._load_policy()
        step = float(p["max_joint_step"])
        self._max_step = cfg.max_joint_step if math.isnan(step) else step
        self._tcp_offset = TCP_OFFSET if math.isnan(float(p["tcp_offset"])) else float(p["tcp_offset"])
        off = [float(v) for v in p["gripper_marker_offset"]]
        if len(off) == 3 and all(math.isnan(v) for v in off):  # from the env config's marker mount
            off = [float(v) for v in gripper_centre_in_marker(self.cfg.gripper_marker_mount, self._tcp_offset)]
        if len(off) != 3 or not all(math.isfinite(v) for v in off):
            raise ValueError(f"parameter 'gripper_marker_offset' must be 3 finite numbers [m] (or 3 NaN: from "
                             f"env_config's gripper_marker_mount), got {off!r}")
        self._gripper_marker_offset = np.array(off)
        # gripper_source camera: the camera's gripper centre corrects the forward kinematics
        self._camera_gripper = (CameraGripper(gripper_centre, _CAMERA_GRIPPER_TOLERANCE_NS)
                                if p["gripper_source"] == "camera" else None)
        self._limits = SafetyLimits(
            max_delta=np.full(6, self._max_step),
            lower=JOINT_LOWER,
            upper=JOINT_UPPER,
            workspace_min=np.asarray(p["workspace_min"], dtype=np.float64),
            workspace_max=np.asarray(p["workspace_max"], dtype=np.float64),
        )
        self._action_space = gym.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)  # the env's
        self._lockstep = p["mode"] == "lockstep"
        grasp = str(p["grasp_source"])
        self._grasp_source = ("status" if p["use_status"] else "io_states") if grasp == "auto" else grasp
        if self._grasp_source == "status" and not p["use_status"]:
            raise ValueError("grasp_source: status needs use_status:=true (a cell has no task status: io_states)")
        self._gripper_io = GripperIO(int(p["gripper_io_fun"]), int(p["gripper_io_pin"]),
                                     float(p["gripper_close_state"]))
        self._io_grasp = bool(p["held_object"]) and self._grasp_source == "io_states"
        wait = float(p["grasp_wait"])
        # real time with the grasp known (held_object): hold still while the gripper closes
        self._grasp_wait = (GraspWait(cfg.grasp_radius, cfg.success_tolerance, wait)
                            if wait > 0 and p["mode"] != "lockstep" and bool(p["held_object"]) else None)
        self._joint_age_ns = int(float(p["input_timeout"]) * 1e9)  # real time: /joint_states stamp age
        self._extra_joints = frozenset(n.strip() for n in str(p["extra_joints"]).split(",") if n.strip())
        self._last_decision_ns = 0
        self.latencies_ms: deque[float] = deque(maxlen=100_000)
        self.decisions = 0
        self.sent = 0
        self.blocked: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        # the driver's state: commands only while the program runs and the robot moves
        self._require_running = bool(p["require_program_running"])
        self._min_scaling = float(p["min_speed_scaling"])
        # what configure creates and cleanup releases (managed); unmanaged: made below, kept
        self.policy: Any = None
        self._subs: list[Any] = []
        self._pubs: list[Any] = []
        self._cmd_pub: Any = None
        self._traj_pub: Any = None
        self._fwd_pub: Any = None
        self._streamer: PositionStreamer | None = None  # forward_position in real time
        self._stream_timer: Any = None
        self._obstacles = False
        self._n_obstacles = 0
        self._object_topic = ""
        self._rules: dict[str, InputRule] = {}
        self._reset_inputs()
        # unmanaged: always active; managed: between the activate and deactivate transitions
        self._active = not self._managed

        # /diagnostics at ~1 Hz: what an operator checks first on a cell (also unconfigured)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics)
        self.create_timer(0.02, self._on_watchdog)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._arm_limit = RateLimiter(1.0, burst=2)
        self.create_service(SetBool, "~/arm", self._on_arm)
        if self._managed:
            self._log.warning(f"{self.get_fully_qualified_name()}: managed (lifecycle) node, UNCONFIGURED: "
                              "nothing is sent; configure loads the checkpoint, activate arms")
            return
        self._open(policy)
        if holder is not None:
            from klsac_ros.training.worker import TrainingWorker

            self._training = TrainingWorker(self, holder, tp, str(p["status_topic"]))
        self._log.info(self._summary())

    def _load_policy(self) -> Any:
        p = self._p
        if not p["checkpoint"]:
            raise ValueError("parameter 'checkpoint' is required (a klsac_core checkpoint directory)")
        policy = load_policy(str(p["checkpoint"]), int(p["seed"]), str(p["signing_key_file"]))
        # the model's state contract (issue 17: set-point reference / state), from its provenance
        cfg = model_env_config(str(p["checkpoint"]), self.cfg)
        if cfg != self.cfg:
            self._log.info(f"env from the model's provenance: {state_contract(cfg)}")
        if cfg.observe_camera_gripper and p["gripper_source"] != "camera":
            raise ValueError(
                f"parameter 'gripper_source' is {p['gripper_source']!r}, but the policy was trained on the gripper "
                f"centre the camera sees (observe_camera_gripper): set gripper_source: camera and run an "
                f"object_localizer on the gripper's marker publishing {p['gripper_pose_topic']!r}")
        self.cfg = cfg
        return policy

    def _reset_inputs(self) -> None:
        """Forget every input and decision state (start, and the managed cleanup)."""
        self._cache = InputCache(_INPUTS)
        self._pending: tuple[int, int] | None = None  # (stamp_ns, received_ns) of the trigger
        self._last_decided_stamp = -1
        self._episode = -1
        self._held = HeldObject()
        if self._camera_gripper is not None:
            self._camera_gripper.reset()
        self._program_running: bool | None = None
        self._speed_scaling: float | None = None

    def _open(self, policy: Any) -> None:
        """Take ``policy`` and create what depends on it: the state layout (15-D / 21-D, +6
        with ``observe_last_action``),
        the input rules, the publishers and the subscriptions (unmanaged: at start; managed:
        the configure transition; the controller publishers are then lifecycle publishers)."""
        p = self._p
        self.policy = policy
        # EnvConfig.observe_last_action (issue 17): the state ends with the previous command's
        # increment (15 -> 21-D, 21 -> 27-D); the env_config says which, the policy's size must agree
        self._observe_last_action = bool(self.cfg.observe_last_action)
        extra = 6 if self._observe_last_action else 0
        dim = _policy_obs_dim(policy)
        if dim is not None and dim not in (OBS_DIM + extra, OBS_DIM_OBSTACLES + extra):
            raise ValueError(
                f"policy_node: the policy reads {dim}-D states, but parameter 'env_config' "
                f"(observe_last_action: {str(self._observe_last_action).lower()}) makes "
                f"{OBS_DIM + extra}-D or {OBS_DIM_OBSTACLES + extra}-D ones")
        self._obstacles = dim == OBS_DIM_OBSTACLES + extra
        self._prev_increment = np.zeros(6)  # in action units; zero at an episode start
        # EnvConfig.action_reference / observe_setpoint (issue 17): the previous target sent
        self._setpoint_reference = self.cfg.action_reference == "setpoint"
        self._setpoint: np.ndarray | None = None  # None: start from the measured joints
        self._n_obstacles = 2 if self._obstacles else 0
        self._obs_low, self._obs_high = observation_bounds(self.cfg, self._obstacles)
        self._rules = self._make_rules(p)

        def pub(msg_type: Any, topic: Any, qos: Any, managed: bool = False) -> Any:
            make = self.create_lifecycle_publisher if managed and self._managed else self.create_publisher
            publisher = make(msg_type, str(topic), qos)
            self._pubs.append(publisher)
            return publisher

        def sub(msg_type: Any, topic: Any, callback: Any, qos: Any) -> None:
            self._subs.append(self.create_subscription(msg_type, str(topic), callback, qos))

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._cmd_pub = pub(JointIncrement, p["command_topic"], record_writer_qos())
        if p["command_interface"] == "trajectory":
            self._traj_pub = pub(JointTrajectory, p["trajectory_topic"], reliable, managed=True)
        elif p["command_interface"] == "forward_position":
            self._fwd_pub = pub(Float64MultiArray, p["forward_topic"], reliable, managed=True)
            if not self._lockstep and float(p["forward_rate"]) > 0:
                self._streamer = PositionStreamer(float(p["forward_rate"]), float(p["velocity_limit"]),
                                                  float(p["velocity_scale"]))
                self._stream_timer = self.create_timer(1.0 / float(p["forward_rate"]), self._on_stream_tick)
        sub(JointState, p["joint_states_topic"], self._on_joint_state, reliable)
        if p["gripper_source"] == "tcp_pose":
            sub(PoseStamped, p["tcp_pose_topic"], self._on_tcp_pose, reliable)
        elif p["gripper_source"] == "camera":
            sub(PoseStamped, p["gripper_pose_topic"], self._on_gripper_pose, reliable)
        self._object_topic = p["object_pose_topic"] if p["object_source"] == "perception" else p["ground_truth_topic"]
        sub(PoseStamped, self._object_topic, self._on_object, reliable)
        sub(PoseStamped, p["target_topic"], self._on_target, reliable)
        if self._obstacles:
            sub(PoseArray, p["obstacles_topic"], self._on_obstacles, reliable)
        if p["use_status"]:
            sub(TaskStatus, p["status_topic"], self._on_status, reliable)
        if self._io_grasp:
            sub(IOStates, p["io_states_topic"], self._on_io_states, reliable)
        latched_in = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        sub(Bool, p["program_running_topic"], self._on_program_running, latched_in)
        sub(Float64, p["speed_scaling_topic"], self._on_speed_scaling, reliable)

    def _close(self) -> None:
        """Disarm and release what :meth:`_open` made (the actor, subscriptions, publishers)."""
        self._active = False
        for subscription in self._subs:
            self.destroy_subscription(subscription)
        for publisher in self._pubs:
            if isinstance(publisher, LifecyclePublisher):
                self.destroy_lifecycle_publisher(publisher)
            else:
                self.destroy_publisher(publisher)
        self._subs, self._pubs = [], []
        self._cmd_pub = self._traj_pub = self._fwd_pub = None
        if self._stream_timer is not None:
            self.destroy_timer(self._stream_timer)
        self._streamer = self._stream_timer = None
        self.policy = None
        self._rules = {}
        self._reset_inputs()

    def _summary(self) -> str:
        p = self._p
        return (
            f"policy_node: {p['mode']}, {'21-D obstacle' if self._obstacles else '15-D grasp'} task"
            f"{' + the previous increment' if self._observe_last_action else ''}, "
            f"object from {self._object_topic}, gripper from {p['gripper_source']}, commands -> "
            f"{p['command_interface']}{' (DRY RUN)' if self._dry_run else ''}, "
            f"max step {self._max_step:.3f} rad"
        )

    # -- lifecycle (managed:=true) ---------------------------------------------------------
    # rclpy runs these in the node's executor, between two callbacks of the single-threaded
    # spin: once a transition has returned, no callback of the old state is still running.
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """configure: load the checkpoint, create the subscriptions and publishers. A bad
        checkpoint (or parameter) fails the transition: logged, the node stays unconfigured."""
        try:
            self._open(self._given_policy if self._given_policy is not None else self._load_policy())
        except Exception as err:  # noqa: BLE001 - a bad checkpoint must not end the node
            self._close()
            self._log.error(f"lifecycle configure FAILED, still unconfigured: {type(err).__name__}: {err}")
            return TransitionCallbackReturn.FAILURE
        _freeze_heap()  # the actor is long-lived too
        self._log.warning(f"lifecycle CONFIGURED (inactive, nothing is sent until activate): {self._summary()}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """activate: ARMED (commands go out, through every gate; ``dry_run``: none)."""
        self._pending = None
        self._last_decided_stamp = -1
        result = super().on_activate(state)  # enables the controller (lifecycle) publishers
        self._active = True
        self._log.warning("lifecycle ACTIVE: " + ("DRY RUN (dry_run): commands computed, none sent" if self._dry_run
                                                  else "ARMED: commands are sent to the controller"))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """deactivate: DISARMED; inputs are still received, nothing is decided or sent."""
        self._active = False
        self._pending = None
        result = super().on_deactivate(state)
        self._log.warning("lifecycle INACTIVE: DISARMED, nothing is sent")
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """cleanup: release the actor, the subscriptions and the publishers."""
        self._close()
        self._log.warning("lifecycle UNCONFIGURED (cleanup): checkpoint, subscriptions and publishers released")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """shutdown (from any state): disarm and release; the node is finalized."""
        self._close()
        self._log.warning(f"lifecycle FINALIZED (shutdown from {state.label}): nothing is sent")
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: disarm, release, back to unconfigured."""
        self._close()
        self._log.error(f"lifecycle error in a transition from {state.label}: released everything, unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _refuse_invalid_transitions(self) -> None:
        """rclpy 7 (Jazzy) raises out of ``change_state`` for a transition id not valid from
        the current state (e.g. activate while unconfigured; ros2/rclpy#1209): the exception
        would end the spin, and with it the node. Answer ``success: false`` instead, as
        rclcpp does; the state is unchanged (rcl refuses before any callback runs)."""
        service = self._service_change_state
        handle = service.callback

        def change_state(request: ChangeState.Request, response: ChangeState.Response) -> ChangeState.Response:
            try:
                return handle(request, response)
            except _rclpy.RCLError as err:
                self._log.warning(f"lifecycle change_state refused: transition {request.transition.id} "
                                  f"is not valid from {self._lifecycle_state()} ({err})")
                response.success = False
                return response

        service.callback = change_state

    def _lifecycle_gate(self) -> str:
        """Why the lifecycle state forbids a command ('' = active, or not managed)."""
        return "" if self._active else f"lifecycle:{self._lifecycle_state()}"

    def _lifecycle_state(self) -> str:
        return str(self._state_machine.current_state[1])  # what <node>/get_state answers

    # -- configuration ---------------------------------------------------------------------
    def _set_priority(self, priority: int) -> None:
        if priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as err:
            self._log.warning(f"sched_priority {priority}: SCHED_FIFO not available ({err}); normal scheduling")
        else:
            self._log.info(f"running with SCHED_FIFO priority {priority}")

    def _make_rules(self, p: dict[str, Any]) -> dict[str, InputRule]:
        timeout_ns = int(float(p["input_timeout"]) * 1e9)
        exact = self._lockstep
        rules: dict[str, InputRule] = {}
        hold_ns = int(float(p["object_hold"]) * 1e9)  # occlusion: the last pose stays usable
        if p["gripper_source"] == "tcp_pose":
            rules["gripper"] = InputRule(exact=exact, timeout_ns=timeout_ns)
        # gripper_source camera: no rule; a decision takes the latest sighting if any
        # (CameraGripper: the kinematics before the first, out of view at the home pose)
        if p["object_source"] == "perception":
            rules["object"] = InputRule(
                exact=False,
                timeout_ns=max(timeout_ns, hold_ns),
                max_lag_ns=max(int(float(p["object_max_lag"]) * 1e9), hold_ns),
                prefer_exact_wait_ns=int(float(p["object_wait"]) * 1e9),
            )
        else:
            rules["object"] = InputRule(exact=exact, timeout_ns=timeout_ns)
        rules["target"] = InputRule(exact=exact, timeout_ns=timeout_ns)
        if self._obstacles:
            rules["obstacles"] = InputRule(exact=exact, timeout_ns=timeout_ns)
        if p["use_status"]:
            rules["status"] = InputRule(exact=exact, timeout_ns=timeout_ns)
        if self._io_grasp:  # unstamped (IOStates has no header): its receipt age only
            rules["io_states"] = InputRule(exact=False, timeout_ns=timeout_ns)
        return rules

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Parameters are read at start; at runtime only ``dry_run: true`` (disarm) is taken.
        Arming is the explicit, logged, rate-limited ``~/arm`` call (managed: the lifecycle
        transition activate of a node started with ``dry_run: false``): a parameter write
        from anywhere on the DDS domain must not start the robot."""
        for param in params:
            if param.name == "dry_run" and not bool(param.value) and self._dry_run:
                how = ("restart with dry_run:=false and activate (lifecycle)" if self._managed
                       else "arm with the ~/arm service")
                self._log.warning(f"refused: dry_run := false at runtime; {how}")
                return SetParametersResult(successful=False, reason=f"arming is not a parameter: {how}")
            if param.name != "dry_run":
                return SetParametersResult(successful=False,
                                           reason=f"{param.name}: read at start only (restart the node to change it)")
        for param in params:
            if bool(param.value) and not self._dry_run:
                self._dry_run = True
                self._log.warning("DISARMED (dry_run := true): commands computed, none sent")
        return SetParametersResult(successful=True)

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """``~/arm`` (std_srvs/SetBool): true arms (commands go to the controller), false
        disarms; logged at WARN, rate limited. Managed: refused either way, arming is the
        lifecycle state (one way to arm, and what ``get_state`` says is what the node does)."""
        if not self._arm_limit.allow():
            response.success, response.message = False, "rate limited"
            return response
        if self._managed:
            response.success = False
            response.message = (f"refused: managed node, arm with the lifecycle transition activate and disarm "
                                f"with deactivate ({self.get_fully_qualified_name()}/change_state)")
            self._log.warning(f"~/arm {bool(request.data)} {response.message}")
            return response
        self._dry_run = not bool(request.data)
        state = "ARMED: commands are sent to the controller" if request.data else "DISARMED: nothing is sent"
        self._log.warning(f"{state} (~/arm {bool(request.data)})")
        response.success, response.message = True, state
        return response

    # -- input callbacks -------------------------------------------------------------------
    def _drop(self, what: str, err: object, cache: str | None = None) -> None:
        """Count and log a message that cannot be used; with ``cache``, the input's last
        value is forgotten too: a bad message (e.g. a pose in an unknown frame) says the
        source is wrong now, so no decision may go on using the value before it."""
        self.dropped[what] = self.dropped.get(what, 0) + 1
        self._log.warning(f"dropped {what} message: {err}", throttle_duration_sec=self._throttle)
        if cache is not None and cache in self._cache.names:
            self._cache.invalidate(cache, "dropped")

    def _store(self, name: str, value: Any, stamp_ns: int, now_ns: int) -> bool:
        try:
            self._cache.update(name, value, stamp_ns, now_ns)
        except ValueError as err:
            self._drop(name, err)
            return False
        return True

    def _on_joint_state(self, msg: JointState) -> None:
        now_ns = time.perf_counter_ns()
        try:
            q = joint_positions_by_name(msg.name, msg.position, JOINT_NAMES, allow_extra=True)
            unknown = [n for n in msg.name if n not in JOINT_NAMES and n not in self._extra_joints]
            if unknown:
                raise ValueError(f"unknown joint names {unknown} (not UR joints, not in extra_joints)")
        except Exception as err:  # noqa: BLE001 - JointNameError, bad types: drop, keep running
            self._drop("joint_states", err)
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if self._camera_gripper is not None:
            self._camera_gripper.add_joints(stamp_ns, q)
        if not self._active:  # managed, inactive: kept (its age is in /diagnostics), nothing decided
            self._store("joints", q, stamp_ns, now_ns)
            return
        if not self._lockstep and not self._fresh_joint_stamp(stamp_ns):
            self._pending = None
            return
        if not self._store("joints", q, stamp_ns, now_ns):
            self._pending = None
            return
        if self._lockstep:
            if stamp_ns == self._last_decided_stamp:
                return  # the simulator re-sent a state we already answered
            if self._pending is None or self._pending[0] != stamp_ns:
                # the first arrival of a state starts its input waits (object_wait,
                # input_timeout); a re-send of the pending state must not restart them, or a
                # state waiting for a hidden marker would wait forever
                self._pending = (stamp_ns, now_ns)
        else:
            period_ns = int(float(self._p["decision_period"]) * 1e9)
            if self._pending is None and now_ns - self._last_decision_ns >= period_ns:
                self._pending = (stamp_ns, now_ns)
            elif self._pending is not None:
                self._pending = (stamp_ns, self._pending[1])
        self._try_decide(now_ns)

    def diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        """``(level, message, values)`` of ``/diagnostics``: counts, latency, the driver's
        state and the age of every input [s] since its last receipt; managed, the lifecycle
        state first (``lifecycle_state``; not commanding unless ``active``)."""
        now = time.perf_counter_ns()
        # the newest 1,000 only: the deque holds up to 100,000 and this runs every period
        lat = np.fromiter(itertools.islice(reversed(self.latencies_ms), 1000), dtype=np.float64)
        values: dict[str, Any] = {"lifecycle_state": self._lifecycle_state()} if self._managed else {}
        values |= {
            "dry_run": self._dry_run, "program_running": self._program_running, "grasp_source": self._grasp_source,
            "speed_scaling": self._speed_scaling, "decisions": self.decisions, "sent": self.sent,
            "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else math.nan,
        }
        for name in self._cache.names:
            sample = self._cache.get(name)
            values[f"age_{name}"] = (now - sample.received_ns) * 1e-9 if sample is not None else math.nan
        values.update({f"blocked_{k}": v for k, v in sorted(self.blocked.items())})
        values.update({f"dropped_{k}": v for k, v in sorted(self.dropped.items())})
        gate = self._command_gate()
        return (1, f"not commanding: {gate}", values) if gate else (0, "commanding", values)

    def _publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics()
        self._diag_pub.publish(diagnostics_msg(DiagnosticArray, DiagnosticStatus, KeyValue, "policy_node: policy",
                                               "klsac_policy", values, level, message, self.get_clock().now().to_msg()))

    def _on_io_states(self, msg: IOStates) -> None:
        """The gripper output's level (``grasp_source: io_states``): the grasp on a cell."""
        try:
            closed = self._gripper_io.closed_in(*io_states_outputs(msg))
            if closed is None:
                raise ValueError(f"no output pin {self._gripper_io.pin} (gripper_io_pin) in the message")
        except Exception as err:  # noqa: BLE001
            self._drop("io_states", err)
            return
        previous = self._cache.get("io_states")
        if previous is None or bool(previous.value[0]) != closed:
            self._log.info(f"gripper output: {'closed' if closed else 'open'} (io_states)")
        now_ns = time.perf_counter_ns()
        if self._store("io_states", [float(closed)], 0, now_ns):
            self._maybe_retry(now_ns)

    def _on_program_running(self, msg: Bool) -> None:
        running = bool(msg.data)
        if running != self._program_running:
            self._log.warning(f"robot program {'running: commands allowed' if running else 'stopped: no commands'}")
        self._program_running = running

    def _on_speed_scaling(self, msg: Float64) -> None:
        value = float(msg.data)
        if not math.isfinite(value):
            self._drop("speed_scaling", f"non-finite {value}")
            self._speed_scaling = None
            return
        self._speed_scaling = value

    def _command_gate(self) -> str:
        """Why no command may go out now ('' = one may): the lifecycle state (managed),
        ``dry_run``, then the driver's state (:meth:`_gate`)."""
        return self._lifecycle_gate() or ("dry_run" if self._dry_run else self._gate())

    def _gate(self) -> str:
        """Why the driver's state forbids a command now ('' = it does not)."""
        if self._require_running and not self._program_running:
            return "program_not_running" if self._program_running is False else "program_not_running:no message yet"
        if self._speed_scaling is not None and self._speed_scaling < self._min_scaling:
            return f"speed_scaling:{self._speed_scaling:.1f} % < {self._min_scaling:.1f} %"
        return ""

    def _fresh_joint_stamp(self, stamp_ns: int) -> bool:
        """Real time: a ``/joint_states`` stamp further than ``input_timeout`` from this
        node's clock (ROS time: the driver's wall clock, or /clock with use_sim_time), or the
        stamp of a state already answered (a frozen driver repeating itself), is no new
        state: nothing is decided on it. (Lock-step re-sends are handled by the pairing.)"""
        if stamp_ns == self._last_decided_stamp:
            self._block("stale:joint_states (the stamp of a state already answered)")
            return False
        now = self.get_clock().now().nanoseconds
        if now > 0 and abs(now - stamp_ns) > self._joint_age_ns:
            self._block(f"stale:joint_states (stamp {(now - stamp_ns) * 1e-9:+.3f} s from the node clock)")
            return False
        return True

    def _on_tcp_pose(self, msg: PoseStamped) -> None:
        now_ns = time.perf_counter_ns()
        try:
            g, stamp_ns = tool_pose_to_gripper(msg, self._tcp_offset)
        except Exception as err:  # noqa: BLE001
            self._drop("tcp_pose", err, "gripper")
            return
        if self._store("gripper", g, stamp_ns, now_ns):
            self._maybe_retry(now_ns)

    def _on_gripper_pose(self, msg: PoseStamped) -> None:
        now_ns = time.perf_counter_ns()
        try:
            g, stamp_ns = marker_pose_to_gripper(msg, self._gripper_marker_offset)
        except Exception as err:  # noqa: BLE001
            self._drop("gripper_pose", err, "gripper")
            if self._camera_gripper is not None:  # the source is wrong now: the kinematics until a good one
                self._camera_gripper.forget_correction()
            return
        if self._store("gripper", g, stamp_ns, now_ns):
            self._maybe_retry(now_ns)

    def _on_object(self, msg: PoseStamped) -> None:
        now_ns = time.perf_counter_ns()
        try:
            b, stamp_ns = position_from_pose_msg(msg)
        except Exception as err:  # noqa: BLE001
            self._drop("object_pose", err, "object")
            return
        if self._store("object", b, stamp_ns, now_ns):
            self._maybe_retry(now_ns)

    def _on_target(self, msg: PoseStamped) -> None:
        now_ns = time.perf_counter_ns()
        try:
            y, stamp_ns = position_from_pose_msg(msg)
        except Exception as err:  # noqa: BLE001
            self._drop("target_pose", err, "target")
            return
        if self._store("target", y, stamp_ns, now_ns):
            self._maybe_retry(now_ns)

    def _on_obstacles(self, msg: PoseArray) -> None:
        now_ns = time.perf_counter_ns()
        try:
            o, stamp_ns = obstacles_from_msg(msg, self._n_obstacles)
        except Exception as err:  # noqa: BLE001
            self._drop("obstacles", err, "obstacles")
            return
        if self._store("obstacles", o, stamp_ns, now_ns):
            self._maybe_retry(now_ns)

    def _on_status(self, msg: TaskStatus) -> None:
        now_ns = time.perf_counter_ns()
        try:
            value, stamp_ns = status_to_array(msg), stamp_to_ns(msg.header.stamp)
        except Exception as err:  # noqa: BLE001
            self._drop("status", err, "status")
            return
        if self._store("status", value, stamp_ns, now_ns):
            if msg.step == 0 and msg.episode != self._episode:
                # A new episode: an object pose seen before it belongs to the old layout.
                self._episode = int(msg.episode)
                self._cache.forget_older("object", stamp_ns)
                if self._camera_gripper is not None:  # the sim draws a new calibration error per episode
                    self._cache.forget_older("gripper", stamp_ns)
                    self._camera_gripper.forget_correction()
                self._held.reset()
                self._prev_increment = np.zeros(6)
                self._setpoint = None
                if self._grasp_wait is not None:
                    self._grasp_wait.reset()
            self._maybe_retry(now_ns)

    def _maybe_retry(self, now_ns: int) -> None:
        if self._pending is not None:
            self._try_decide(now_ns)

    def _on_watchdog(self) -> None:
        if self._pending is not None:
            self._try_decide(time.perf_counter_ns())

    def _on_stream_tick(self) -> None:
        """forward_position in real time: the next velocity-limited setpoint towards the last
        decision's target (:class:`~klsac_ros.safety.PositionStreamer`), while every gate
        stays open and the joint states stay fresh; otherwise the stream ends where it is
        (the controller holds the last setpoint)."""
        streamer = self._streamer
        if streamer is None or not streamer.active or self._fwd_pub is None:
            return
        reason = self._command_gate()
        joints = self._cache.get("joints")
        if not reason and (joints is None or time.perf_counter_ns() - joints.received_ns > self._joint_age_ns):
            reason = "stale:joint_states"
        if reason:
            streamer.stop()
            self._block(f"stream_stopped:{reason}")
            return
        setpoint = streamer.next()
        if setpoint is not None:
            self._fwd_pub.publish(forward_command_msg(setpoint))

    # -- decision --------------------------------------------------------------------------
    def _block(self, reason: str) -> None:
        key = reason.split(":")[0] if reason else "unknown"
        self.blocked[key] = self.blocked.get(key, 0) + 1
        self._log.warning(f"no command: {reason}", throttle_duration_sec=self._throttle)

    def _try_decide(self, now_ns: int) -> None:
        pending = self._pending
        if pending is None:
            return
        stamp_ns, received_ns = pending
        joints = self._cache.get("joints")
        if joints is None or joints.stamp_ns != stamp_ns:
            self._pending = None
            return
        result = pair_inputs(self._cache, self._rules, stamp_ns, received_ns, now_ns)
        if result.verdict is Pairing.WAIT:
            return
        if self._training is not None and result.verdict is Pairing.READY and result.values is not None:
            obs = self._observation(joints.value, result.values, stamp_ns,
                                    setpoint=self._valid_setpoint(joints.value))
            todo = self._training.step(obs, stamp_ns)
            if todo == "wait":
                return  # lock-step training: stays pending until the trainer caught up
            if todo == "skip":
                self._pending = None  # episode over / reset on its way: a re-sent state retries
                return
        if (result.verdict is Pairing.READY and result.values is not None
                and self._closing_gripper(joints.value, result.values, now_ns)):
            return  # stays pending: the closed gripper's re-sent state (or a newer one) decides
        self._pending = None
        self._last_decision_ns = received_ns
        if result.verdict is Pairing.STALE:
            self._block(result.reason)  # a re-sent state with this stamp is tried again
            return
        self._last_decided_stamp = stamp_ns
        assert result.values is not None
        values = result.values
        status = values.get("status")
        if status is not None and (status[0] > 0 or status[1] > 0):
            self.blocked["episode_over"] = self.blocked.get("episode_over", 0) + 1
            return
        self._decide(joints.value, values, stamp_ns, received_ns)

    def _grasped(self, values: Any) -> bool | None:
        """Whether the gripper holds the object by ``grasp_source`` (None: not known)."""
        if self._io_grasp:
            return bool(values["io_states"][0] > 0)
        status = values.get("status")
        return bool(status[4] > 0) if status is not None and len(status) >= 5 else None

    def _closing_gripper(self, q: np.ndarray, values: Any, now_ns: int) -> bool:
        """Real time: withhold the decision on a state at which gripper_node closes the
        gripper until the grasp is reported (:class:`~klsac_ros.gripper.GraspWait`,
        ``grasp_wait`` seconds at most), as the environment's state after that step is
        already grasped."""
        if self._grasp_wait is None:
            return False
        grasped = self._grasped(values)
        if grasped is None:
            return False
        g = self._measured_gripper(q, values)
        before = self._grasp_wait.timeouts
        wait = self._grasp_wait.update(g, values["object"], values["target"], grasped, now_ns * 1e-9)
        if self._grasp_wait.timeouts > before:
            self._log.warning(f"grasp_wait: the gripper did not report closed within "
                              f"{self._grasp_wait.timeout:g} s; acting on")
        if wait:
            self._block("waiting:grasp")
        return wait

    def _measured_gripper(self, q: np.ndarray, values: Any) -> np.ndarray:
        """The measured gripper centre of a paired set of inputs: the TCP pose's, the forward
        kinematics of ``q``, or with ``gripper_source: camera`` the forward kinematics
        corrected by the latest sighting of the gripper's marker
        (:class:`~klsac_ros.state.CameraGripper`; the kinematics alone before one)."""
        cam = self._camera_gripper
        if cam is not None:
            sample = self._cache.get("gripper")
            if sample is not None:
                cam.sighting(sample.value, sample.stamp_ns)
            if not cam.seen:
                self._log.warning("gripper_source camera: the gripper's marker not seen yet this episode: the "
                                  "kinematic gripper centre", throttle_duration_sec=max(self._throttle, 5.0))
            return cam.gripper(q)
        if "gripper" in values:
            return np.asarray(values["gripper"], dtype=np.float64)
        return gripper_centre(q)

    def _object_position(self, g: np.ndarray, values: Any, stamp_ns: int) -> np.ndarray:
        """The object position of the state: the perceived pose, or with ``held_object`` and
        a grasp (``grasp_source``: the task status, or the gripper output in io_states), the
        held object carried by the gripper (:class:`~klsac_ros.state.HeldObject`) while the
        marker is hidden."""
        if not self._p["held_object"]:
            return np.asarray(values["object"], dtype=np.float64)
        grasped = self._grasped(values)  # io_states: paired with the state (rules["io_states"])
        if grasped is None:
            return np.asarray(values["object"], dtype=np.float64)
        sample = self._cache.get("object")
        if self._lockstep:
            fresh = sample is not None and sample.stamp_ns == stamp_ns
        else:
            fresh = sample is not None and stamp_ns - sample.stamp_ns <= int(float(self._p["decision_period"]) * 1e9)
        return self._held.position(grasped, g, values["object"], fresh)

    def _valid_setpoint(self, q: np.ndarray) -> np.ndarray | None:
        """The previous target sent, what the next increment is added to with
        ``EnvConfig.action_reference: setpoint``, while the measured arm ``q`` is within twice
        ``max_joint_step`` of it (the env's wind-up bound; further, something else moved the
        arm and it is stale: dropped). None: the increment goes on the measured joints."""
        sp = self._setpoint
        if sp is not None and float(np.max(np.abs(sp - q))) > 2 * self._max_step + 1e-9:
            self._log.warning("the arm is more than 2 * max_joint_step from the last target sent: "
                              "starting the set-point from the measured joints", throttle_duration_sec=self._throttle)
            self._setpoint = sp = None
        return sp

    def _observation(self, q: np.ndarray, values: Any, stamp_ns: int, g: np.ndarray | None = None,
                     setpoint: np.ndarray | None = None) -> np.ndarray:
        """The state vector of a paired set of inputs (``g``: the measured gripper centre,
        default from the TCP pose topic or the forward kinematics; ``setpoint``:
        ``_valid_setpoint``'s), as ``_decide`` builds it. The arm's part is
        ``task.state_arm``'s, as the env's."""
        if g is None:
            g = self._measured_gripper(q, values)
        q_s, g_s = state_arm(self.cfg, q, g, setpoint)
        obstacles = values.get("obstacles") if self._obstacles else None
        return build_observation(q_s, g_s, self._object_position(g, values, stamp_ns), values["target"], obstacles,
                                 low=self._obs_low, high=self._obs_high, last_action=self._last_action())

    def _last_action(self) -> np.ndarray | None:
        """The state's previous increment (``EnvConfig.observe_last_action``), else None."""
        return self._prev_increment if self._observe_last_action else None

    def _decide(self, q: np.ndarray, values: Any, stamp_ns: int, received_ns: int) -> None:
        ready_ns = time.perf_counter_ns()
        if self._training is not None:
            reason = self._command_gate()
            if reason:
                # training draws no action for a state whose command cannot go out: the
                # sampler's stream (and so the run) must not depend on when the driver's
                # state arrived; a re-send of the state is decided anew
                self._block(reason)
                self._last_decided_stamp = -1
                return
        g_fk = gripper_centre(q)
        g = self._measured_gripper(q, values)
        sp = self._valid_setpoint(q)
        try:
            obs = self._observation(q, values, stamp_ns, g, sp)
            action = np.asarray(self.policy.predict(obs, deterministic=bool(self._p["deterministic"])), dtype=np.float64)
            action = action.reshape(6)
            raw_action = action  # what a training transition stores (as klsac_core.training does)
            if not np.all(np.isfinite(action)):
                raise ValueError(f"actor returned non-finite action {action.tolist()}")
            # exactly the in-process mapping (klsac_core.training: scale_action -> env.step)
            action = np.clip(scale_action(action, self._action_space).astype(np.float64), -1.0, 1.0)
            delta = action * self._max_step
            if sp is None:
                result = clamp_increment(q, delta, self._limits, gripper_centre, g_fk)
            else:  # on the set-point, with no wind-up past the measured arm (as the env)
                delta = np.clip(sp + delta, q - 2 * self._max_step, q + 2 * self._max_step) - sp
                result = clamp_increment(sp, delta, self._limits, gripper_centre)
        except StateOutsideLimitsError as err:
            self._log.error(str(err), throttle_duration_sec=self._throttle)
            self._block("state_outside_joint_limits")
            return
        except Exception as err:  # noqa: BLE001 - never die on one bad state
            self._block(f"error:{err}")
            return
        self.decisions += 1
        stamp = ns_to_time(stamp_ns)
        reason = self._command_gate()
        if not reason:
            if self._traj_pub is not None:
                duration = trajectory_duration(  # the measured arm's move (two steps at most)
                    result.target - q,
                    float(self._p["velocity_limit"]),
                    float(self._p["velocity_scale"]),
                    float(self._p["min_trajectory_duration"]),
                )
                # lock-step: the stamp names the state answered (the sim drops older ones);
                # real time: zero stamp = "start now" for the joint trajectory controller.
                self._traj_pub.publish(trajectory_msg(result.target, duration, stamp if self._lockstep else None))
            elif self._fwd_pub is not None:
                if self._streamer is None:  # lock-step: one command is one simulator step
                    self._fwd_pub.publish(forward_command_msg(result.target))
                else:  # real time: velocity-limited setpoints at forward_rate (_on_stream_tick)
                    self._streamer.set_target(result.target, q)
                    self._on_stream_tick()
            else:
                reason = "command_interface:none"
        sent = reason == ""
        # the increment this state's command executes (the env's last_action: the target
        # clamped, in action units); nothing sent: the arm holds, the next state reads zero
        self._prev_increment = result.delta / self._max_step if sent else np.zeros(6)
        if self._setpoint_reference:  # nothing sent: the arm holds where it is, start from there
            self._setpoint = np.asarray(result.target, dtype=np.float64).copy() if sent else None
        if not sent:
            # nothing went out for this state: a re-send of it (or, in real time, the same
            # stamp again, e.g. a resting simulator after the program resumes) is decided anew
            self._last_decided_stamp = -1
        if self._training is not None and sent:
            self._training.on_decision(obs, raw_action)
        done_ns = time.perf_counter_ns()
        latency_ms = (done_ns - received_ns) * 1e-6
        compute_ms = (done_ns - ready_ns) * 1e-6
        self.latencies_ms.append(latency_ms)
        if sent:
            self.sent += 1
        else:
            self._log.info(
                f"{reason}: would send {np.round(result.target, 4).tolist()}", throttle_duration_sec=self._throttle
            )
        if result.clamped:
            self._log.info(f"increment clamped by {', '.join(result.clamped)}", throttle_duration_sec=self._throttle)
        self._cmd_pub.publish(
            joint_increment_msg(
                JointIncrement, stamp, obs, action, result.delta, result.target, sent, reason, latency_ms, compute_ms
            )
        )


def _freeze_heap() -> None:
    """Everything allocated so far (torch, the actor, the env code) is long-lived: keep the
    garbage collector from re-scanning it in the middle of a control callback."""
    gc.collect()
    gc.freeze()


def main(args: list[str] | None = None) -> None:
    """Console entry point ``policy_node`` (a bad checkpoint or parameter: one clear line)."""
    run_node("policy_node", PolicyNode, args, start_errors=(CheckpointError, ValueError), before_spin=_freeze_heap)

if __name__ == "__main__":
    main()
