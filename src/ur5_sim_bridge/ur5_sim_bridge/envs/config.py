"""Typed configuration of the UR5 grasping environments (``config/ur5_env.yaml``).

All lengths in metres, angles in radians (``camera_fov_y_deg`` in degrees), positions in the
UR5 ``base_link`` frame (robot base at the world origin, z up, table top at
``table_top_z``). Every field is validated in ``__post_init__``; a bad value raises
``ValueError`` naming the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from .kinematics import HOME_Q, JOINT_LOWER, JOINT_UPPER, JOINT_VELOCITY_LIMIT

__all__ = ["STATE_CONTRACT", "EnvConfig", "load_env_config", "state_contract", "with_state_contract"]

Region = tuple[tuple[float, float], tuple[float, float]]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class EnvConfig:
    """Parameters of ``UR5GraspEnv`` (both tasks of Section 4.2 of the paper)."""

    # --- episode and control -------------------------------------------------------------
    #: Episode length (Section 4.1: 20 steps); reaching it sets ``truncated``.
    max_episode_steps: int = 20
    #: Joint increment [rad] for an action component of +-1. 0.12 rad: the scripted expert
    #: grasps the cube after at most 7 steps (mean 5.5) and has placed it after at most 13
    #: (with obstacles 17) of the 20 steps, and 0.12 rad per 41.7 ms control step is 2.9 rad/s,
    #: below the UR5 velocity limit of pi rad/s (validated against
    #: ``substeps * physics_time_step``).
    max_joint_step: float = 0.12
    #: Physics time step [s] (pybullet default 240 Hz).
    physics_time_step: float = 1.0 / 240.0
    #: Physics steps per control step: 10 -> 41.7 ms control period, >= 2k env steps/s.
    substeps: int = 10
    #: Constraint-solver iterations per physics step. pybullet's default is 50; 20 keeps
    #: the grasp tests and the 0.3 mm place accuracy while holding the cube costs ~40 %
    #: less (10 loses accuracy: the cube shifts ~1 cm in the grip).
    solver_iterations: int = 20
    #: Joint torque limits = this x the UR5 URDF efforts (150/28 N m). At 1x the motors
    #: saturate and end a full-scale step 20-80 % short (the arm lags the command); at 10x
    #: they track the interpolated targets within 1e-3 rad, like the real controller does.
    arm_torque_scale: float = 10.0
    #: Fixed initial joint configuration (tool pointing down above the table).
    home_q: tuple[float, ...] = tuple(float(v) for v in HOME_Q)
    #: End the episode (``terminated``) on any arm/gripper contact with table or obstacle.
    terminate_on_collision: bool = True
    #: Also end it once the cube rests at the target (off by default: Eq. (26) keeps paying
    #: for staying at the goal, as in the paper's 20-step episodes).
    terminate_on_success: bool = False

    # --- reward, Eq. (26)/(27) and Table 2 -------------------------------------------------
    e1: float = 10.0
    e2: float = 10.0
    e3: float = 1000.0
    #: Subtract e3 on collisions in the task *without* obstacles too. Eq. (26) of the paper
    #: has no penalty term there (a table contact only ends the episode) and Eq. (27) applies
    #: e3 in the obstacle task, so the default is False. True was this package's behaviour
    #: before 2026-12-13; the committed comparison (benchmarks/results/comparison) ran it.
    #: Measured in benchmarks/results/critic_gradient.md: with e3 = 1000 on table contacts
    #: the soft Q-function of the early random data points away from the cube.
    e3_without_obstacles: bool = False
    #: Distances below this are truncated in Eq. (26) (finite reward at zero distance).
    min_distance: float = 0.02
    #: "paper": Eq. (26)/(27). "progress" (an option for the learning research, not the
    #: paper): potential-based progress ``progress_scale * (Phi(s') - Phi(s))`` with
    #: ``Phi = -(d(b,g) + d(b,y))``, plus ``grasp_bonus`` on the step the cube is grasped and
    #: ``place_bonus`` on every step it rests at the target, minus e3 on a penalised contact.
    #: No reward for merely staying alive, which Eq. (26)'s positive 1/d terms pay
    #: (docs/learning.md: the critic learns to avoid contacts rather than to place).
    reward_mode: str = "paper"
    progress_scale: float = 100.0
    grasp_bonus: float = 10.0
    place_bonus: float = 10.0

    # --- gripper and grasp ----------------------------------------------------------------
    #: Who closes and opens the gripper. "auto" (the paper's tasks, the default): the env
    #: itself, by the rule of ``grasp_radius`` and ``success_tolerance`` below (grasp_env's
    #: module docstring). "external": only ``UR5GraspEnv.command_gripper(close)`` does, as on
    #: a real cell where the gripper is an I/O call (sim_node ``gripper_mode: io``: the UR
    #: driver's ``set_io`` service; klsac_ros ``gripper_node`` applies the same rule).
    gripper_control: str = "auto"
    #: The object position in the state while the cube is grasped. False (the paper's state,
    #: the default): the true position. True: what a cell can estimate with the marker hidden
    #: by the gripper, ``task.HeldObject`` (the gripper centre plus the offset of the last
    #: position before the close), as ``policy_node`` does. In the simulator the friction
    #: grasp lets the cube slide and press into the table after the close; a policy trained
    #: on the true position relies on seeing that, which no camera on a cell can
    #: (docs/real_cell.md, "The grasp on a cell").
    observe_held_object: bool = False
    #: Append the previous control step's joint increment (in action units, [-1, 1]) to the
    #: state (15 -> 21-D, 21 -> 27-D): under an actuation latency the previous command still
    #: runs when the next one arrives, and a state without it cannot tell (issue 17). The
    #: increment executed (the target clamped to the joint limits), zero after a reset.
    #: ``policy_node`` builds the same state from its own previous command when its
    #: ``env_config`` sets this; the lookahead is ``task.lookahead_model_contact_last_action``.
    observe_last_action: bool = False
    #: What an action's increment is added to. "measured" (the paper's, the default): the
    #: measured joints, ``q_target = q + a * max_joint_step``. "setpoint": the previous
    #: command's target, as a servo loop integrates its commands on its own set-point. The
    #: two agree when the arm tracks its command within the step (the nominal world, to the
    #: tracking error); under an actuation latency the measured joints lag the set-point by
    #: the part of the previous command still to run, so "measured" takes that much off
    #: every increment (a full-speed motion at 4 substeps of latency runs at 0.70 of its
    #: speed, ``benchmarks/results/ablations/sim2real_setpoint_*``) and "setpoint" does not.
    #: The target is bounded to ``max_joint_step`` around the set-point and to twice that
    #: around the measured joints (a blocked arm cannot wind the set-point up). Issue 17.
    action_reference: str = "measured"
    #: The state's joints (and the gripper centre computed from them) are the previous
    #: command's set-point instead of the measured joints (the home pose after a reset).
    #: With ``action_reference: setpoint`` the state then moves by exactly the commanded
    #: increment whatever the actuation latency and tracking lag, which a policy node knows
    #: without measuring anything (it sent the set-point); the grasp, contacts and reward
    #: stay those of the measured arm. Requires ``action_reference: setpoint``. Issue 17.
    observe_setpoint: bool = False
    #: With ``observe_setpoint``, keep the state's gripper centre the measured one (the
    #: forward kinematics of the measured joints, or the TCP pose a node reads): the joints
    #: show what the next increment is added to, the gripper where the arm is, so an arm
    #: held back (by the cube it pushes, by the latency) shows in the state. Issue 17.
    observe_measured_gripper: bool = False
    #: The state's gripper centre is the one the camera sees (a marker on the gripper,
    #: localised like the cube: ``object_localizer`` with the gripper marker's id, published
    #: on ``gripper_pose``), not the forward kinematics of the measured joints. The same
    #: camera sees the cube, so its calibration residual (``object_position_bias``,
    #: ``camera_pose_error``) moves both alike and a joint calibration error (``joint_offset``)
    #: does not enter the gripper-to-cube vector the grasp depends on. While the marker is out of
    #: view the kinematics corrected by its last sighting (``task.CameraGripper``). In the
    #: nominal world the two are the same number. Requires ``observe_measured_gripper`` with
    #: ``observe_setpoint`` (else the gripper centre is the set-point's kinematics). Issue 17.
    observe_camera_gripper: bool = False
    #: The gripper closes when the gripper centre is within this distance of the cube centre.
    grasp_radius: float = 0.02
    #: Success (and automatic release of a held cube) when the cube centre is within this
    #: distance of the target position (cube centre resting on the target).
    success_tolerance: float = 0.03
    #: Distance between the finger pads when open (RG2: up to 110 mm).
    gripper_open_width: float = 0.085
    #: Finger motor force [N] (RG2: 3-40 N).
    gripper_force: float = 40.0
    #: Finger speed [m/s] per finger (open -> holding the 4 cm cube in 45 ms).
    gripper_speed: float = 0.5
    #: Physics steps spent closing (arm held still) when the grasp triggers.
    grasp_substeps: int = 16
    #: Physics steps the arm is held still at the target before the gripper opens (a
    #: cube released while moving would be thrown).
    settle_substeps: int = 6
    #: Physics steps spent opening at the target before success is evaluated.
    release_substeps: int = 16
    finger_friction: float = 1.5
    object_friction: float = 1.0
    #: Cube edge length and mass (4 cm cube).
    object_size: float = 0.04
    object_mass: float = 0.05

    # --- scene ----------------------------------------------------------------------------
    #: Height of the table top in base_link (robot base stands on the table).
    table_top_z: float = 0.0
    #: Half side of the (square) table top centred under the robot; covers the arm's reach.
    table_half_extent: float = 1.3
    #: Cube spawn region ((x_min, x_max), (y_min, y_max)).
    object_region: Region = ((0.36, 0.58), (-0.04, 0.26))
    #: Target spawn region.
    target_region: Region = ((0.36, 0.58), (-0.04, 0.26))
    #: Minimum cube-target distance (xy) in the task without obstacles.
    min_object_target_distance: float = 0.12
    #: Obstacle box size (x, y, z), static boxes standing on the table.
    obstacle_size: Vec3 = (0.05, 0.05, 0.07)
    #: Region of obstacle centres.
    obstacle_region: Region = ((0.33, 0.62), (-0.08, 0.30))
    #: Minimum xy distance from an obstacle centre to the cube and the target (room for the
    #: open fingers) and between the two obstacles.
    obstacle_clearance: float = 0.09
    #: Minimum cube-target distance in the obstacle task (obstacle 1 stands between them).
    obstacle_min_object_target_distance: float = 0.2
    #: Obstacle 1 is placed on the cube-target segment (at a fraction 0.5 +- 0.05) shifted
    #: sideways by up to this much.
    obstacle_jitter: float = 0.02

    # --- camera (simulated RealSense D435i colour + aligned depth) --------------------------
    camera_width: int = 640
    camera_height: int = 480
    #: Vertical field of view: 42.5 deg gives fx = fy ~ 617 px at 640x480 like the D435i.
    camera_fov_y_deg: float = 42.5
    camera_eye: Vec3 = (0.86, 0.11, 0.55)
    camera_target: Vec3 = (0.52, 0.11, 0.0)
    camera_up: Vec3 = (0.0, 0.0, 1.0)
    camera_near: float = 0.1
    camera_far: float = 4.0
    #: Render an RGB-D frame inside every step() (``info["rgbd"]``); off by default.
    render_in_step: bool = False

    # --- ArUco markers --------------------------------------------------------------------
    aruco_dictionary: str = "DICT_4X4_50"
    object_marker_id: int = 1
    #: Black-square side of the marker on the cube's top face (inside a white margin).
    object_marker_size: float = 0.032
    calibration_marker_id: int = 0
    calibration_marker_size: float = 0.08
    #: Centre of the calibration marker's face (on the table top).
    calibration_marker_position: Vec3 = (0.68, 0.11, 0.001)
    #: Rotation of the calibration marker about z; marker x = base x at 0.
    calibration_marker_yaw: float = 0.0
    #: The gripper's marker (rendered only with ``observe_camera_gripper``): id, black-square
    #: side, and its mount: the marker frame (x right, y up in the print, z out of it) in the
    #: flange frame tool0 as ``(x, y, z, roll, pitch, yaw)`` [m, rad; R = Rz Ry Rx]. The
    #: default is a 30 mm marker on a bracket at the RG2 body's -y face (the side that faces
    #: the camera at the home pose), tilted 45 deg up towards it. A cell measures its own mount
    #: (``kinematics.gripper_centre_in_marker`` gives policy_node's ``gripper_marker_offset``).
    gripper_marker_id: int = 3
    gripper_marker_size: float = 0.03
    gripper_marker_mount: tuple[float, float, float, float, float, float] = (0.0, -0.062, 0.06, 2.356194490192345,
                                                                           0.0, 0.0)

    def __post_init__(self) -> None:
        self._validate()

    # ------------------------------------------------------------------------------------
    @property
    def control_period(self) -> float:
        """Duration of one control step [s]."""
        return self.substeps * self.physics_time_step

    @property
    def target_z(self) -> float:
        """z of the cube centre resting on the table (target and spawn height)."""
        return self.table_top_z + 0.5 * self.object_size

    def replace(self, **changes: Any) -> EnvConfig:
        """Copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict (lists instead of tuples), the YAML layout."""
        out: dict[str, Any] = {}
        for f in fields(self):
            out[f.name] = _to_plain(getattr(self, f.name))
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Build from a mapping of field names (unknown keys raise ValueError)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown EnvConfig field(s): {', '.join(unknown)}")
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in data:
                kwargs[f.name] = _to_tuple(data[f.name])
        return cls(**kwargs)

    # ------------------------------------------------------------------------------------
    def _validate(self) -> None:
        def fail(name: str, msg: str) -> None:
            raise ValueError(f"EnvConfig.{name}: {msg}")

        for name in ("max_episode_steps", "substeps", "solver_iterations", "camera_width", "camera_height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                fail(name, f"must be a positive integer, got {v!r}")
        for name in ("grasp_substeps", "settle_substeps", "release_substeps", "object_marker_id", "calibration_marker_id",
                     "gripper_marker_id"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                fail(name, f"must be a non-negative integer, got {v!r}")
        positive = (
            "max_joint_step", "physics_time_step", "arm_torque_scale", "min_distance", "grasp_radius",
            "success_tolerance", "gripper_open_width", "gripper_force", "gripper_speed",
            "finger_friction", "object_friction", "object_size", "object_mass",
            "table_half_extent", "obstacle_clearance", "camera_fov_y_deg", "camera_near",
            "camera_far", "object_marker_size", "calibration_marker_size", "gripper_marker_size",
        )
        for name in positive:
            v = getattr(self, name)
            if not _is_real(v) or not math.isfinite(v) or v <= 0:
                fail(name, f"must be a finite positive number, got {v!r}")
        if self.reward_mode not in ("paper", "progress"):
            fail("reward_mode", f"must be 'paper' or 'progress', got {self.reward_mode!r}")
        if self.action_reference not in ("measured", "setpoint"):
            fail("action_reference", f"must be 'measured' or 'setpoint', got {self.action_reference!r}")
        if self.gripper_control not in ("auto", "external"):
            fail("gripper_control", f"must be 'auto' or 'external', got {self.gripper_control!r}")
        non_negative = ("e1", "e2", "e3", "progress_scale", "grasp_bonus", "place_bonus", "min_object_target_distance",
                        "obstacle_min_object_target_distance", "obstacle_jitter")
        for name in non_negative:
            v = getattr(self, name)
            if not _is_real(v) or not math.isfinite(v) or v < 0:
                fail(name, f"must be a finite non-negative number, got {v!r}")
        for name in ("table_top_z", "calibration_marker_yaw"):
            v = getattr(self, name)
            if not _is_real(v) or not math.isfinite(v):
                fail(name, f"must be a finite number, got {v!r}")
        for name in ("terminate_on_collision", "terminate_on_success", "render_in_step",
                     "e3_without_obstacles", "observe_held_object", "observe_last_action", "observe_setpoint",
                     "observe_measured_gripper", "observe_camera_gripper"):
            if not isinstance(getattr(self, name), bool):
                fail(name, f"must be a bool, got {getattr(self, name)!r}")
        if self.observe_setpoint and self.action_reference != "setpoint":
            fail("observe_setpoint", f"requires action_reference: setpoint (the state's joints are the set-point the "
                 f"next increment is added to), got action_reference {self.action_reference!r}")
        if self.observe_measured_gripper and not self.observe_setpoint:
            fail("observe_measured_gripper", "requires observe_setpoint: true (without it the gripper centre is the "
                 "measured one already)")
        if self.observe_camera_gripper and self.observe_setpoint and not self.observe_measured_gripper:
            fail("observe_camera_gripper", "with observe_setpoint requires observe_measured_gripper: true (else the "
                 "state's gripper centre is the set-point's forward kinematics, which no camera sees)")

        max_vel_step = JOINT_VELOCITY_LIMIT * self.control_period
        if self.max_joint_step > max_vel_step + 1e-12:
            fail(
                "max_joint_step",
                f"{self.max_joint_step} rad per {self.control_period:.4f} s control step exceeds "
                f"the UR5 velocity limit (pi rad/s -> at most {max_vel_step:.4f} rad); "
                "increase substeps or lower max_joint_step",
            )
        home = self.home_q
        if len(home) != 6 or not all(_is_real(v) and math.isfinite(v) for v in home):
            fail("home_q", f"must be 6 finite numbers, got {home!r}")
        if any(v < lo or v > hi for v, lo, hi in zip(home, JOINT_LOWER, JOINT_UPPER)):
            fail("home_q", "outside the joint limits")

        for name in ("object_region", "target_region", "obstacle_region"):
            _check_region(name, getattr(self, name), self.table_half_extent, fail)
        for name in ("obstacle_size", "camera_eye", "camera_target", "camera_up",
                     "calibration_marker_position"):
            v = getattr(self, name)
            if len(v) != 3 or not all(_is_real(x) and math.isfinite(x) for x in v):
                fail(name, f"must be 3 finite numbers, got {v!r}")
        if any(x <= 0 for x in self.obstacle_size):
            fail("obstacle_size", "all sides must be positive")
        if self.camera_fov_y_deg >= 180:
            fail("camera_fov_y_deg", "must be below 180")
        if self.camera_far <= self.camera_near:
            fail("camera_far", "must exceed camera_near")
        view = [e - t for e, t in zip(self.camera_eye, self.camera_target)]
        if math.hypot(*view) < 1e-6:
            fail("camera_target", "coincides with camera_eye")
        cross = _cross(view, list(self.camera_up))
        if math.hypot(*cross) < 1e-6:
            fail("camera_up", "is parallel to the viewing direction")
        if self.object_marker_size >= self.object_size:
            fail("object_marker_size", "must be smaller than object_size (white margin)")
        if self.gripper_open_width <= self.object_size:
            fail("gripper_open_width", "must exceed object_size")
        if self.gripper_open_width > 0.085 + 1e-9:
            fail("gripper_open_width", "the finger joints allow at most 0.085 m")
        if not self.aruco_dictionary.startswith("DICT_"):
            fail("aruco_dictionary", f"not an OpenCV predefined dictionary name: {self.aruco_dictionary!r}")
        if self.object_marker_id == self.calibration_marker_id:
            fail("calibration_marker_id", "must differ from object_marker_id")
        if self.gripper_marker_id in (self.object_marker_id, self.calibration_marker_id):
            fail("gripper_marker_id", "must differ from object_marker_id and calibration_marker_id")
        mount = self.gripper_marker_mount
        if len(mount) != 6 or not all(_is_real(v) and math.isfinite(v) for v in mount):
            fail("gripper_marker_mount", f"must be 6 finite numbers (x, y, z, roll, pitch, yaw), got {mount!r}")
        if self.calibration_marker_position[2] < self.table_top_z:
            fail("calibration_marker_position", "z is below the table top")


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _cross(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _check_region(name: str, region: Any, half_extent: float, fail: Any) -> None:
    try:
        (x0, x1), (y0, y1) = region
    except (TypeError, ValueError):
        fail(name, f"must be ((x_min, x_max), (y_min, y_max)), got {region!r}")
        return
    vals = (x0, x1, y0, y1)
    if not all(_is_real(v) and math.isfinite(v) for v in vals):
        fail(name, f"must contain finite numbers, got {region!r}")
    if not (x0 < x1 and y0 < y1):
        fail(name, f"needs min < max on both axes, got {region!r}")
    if max(abs(v) for v in vals) > half_extent:
        fail(name, "lies outside the table")


def _to_tuple(v: Any) -> Any:
    if isinstance(v, list):
        return tuple(_to_tuple(x) for x in v)
    return v


def _to_plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_to_plain(x) for x in v]
    return v


def load_env_config(path: str | Path) -> EnvConfig:
    """Load an ``EnvConfig`` from a YAML mapping of field names (missing keys: defaults).

    The file may also nest the mapping under a top-level ``ur5_env:`` key.

    Raises:
        ValueError: unknown keys, a malformed file, or an invalid value (names the field).
        FileNotFoundError: the file does not exist.
    """
    text = Path(path).read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML: {err}") from err
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of EnvConfig fields")
    if set(data) == {"ur5_env"}:
        data = data["ur5_env"] or {}
    try:
        return EnvConfig.from_dict(data)
    except TypeError as err:
        raise ValueError(f"{path}: {err}") from err


#: The EnvConfig fields that decide what a policy's state holds and what its action is added
#: to: a trained policy runs only in a world whose values equal its training env's. An
#: exported model records them (``provenance.json`` key ``env_config``), and
#: :func:`with_state_contract` puts them into the config a node or a benchmark runs it with.
STATE_CONTRACT = ("action_reference", "observe_setpoint", "observe_measured_gripper", "observe_last_action",
                  "observe_camera_gripper")


def state_contract(cfg: EnvConfig) -> dict[str, Any]:
    """The :data:`STATE_CONTRACT` fields of ``cfg``."""
    return {name: getattr(cfg, name) for name in STATE_CONTRACT}


def with_state_contract(cfg: EnvConfig, contract: dict[str, Any] | None, source: str = "the policy",
                        given: str = "the env config") -> EnvConfig:
    """``cfg`` with the state contract of a trained policy (``contract``: its
    :func:`state_contract`; None: the defaults', a model exported before the contract was
    recorded). A field ``cfg`` leaves at its default takes the policy's value; a field it
    sets otherwise must equal the policy's.

    Raises:
        ValueError: a field set in ``cfg`` disagrees with the policy's, or ``contract`` names
            an unknown field (the message names each field, ``source`` and ``given``).
    """
    # a field missing from a model's record (exported before the field existed) is the default's
    want = {**state_contract(EnvConfig()), **({} if contract is None else dict(contract))}
    unknown = sorted(set(want) - set(STATE_CONTRACT))
    if unknown:
        raise ValueError(f"{source}: unknown state-contract field(s) {', '.join(unknown)} (known: "
                         f"{', '.join(STATE_CONTRACT)})")
    default = EnvConfig()
    clash = [f"{k}: {want[k]!r} (trained) vs {getattr(cfg, k)!r} ({given})" for k in want
             if getattr(cfg, k) != getattr(default, k) and getattr(cfg, k) != want[k]]
    if clash:
        raise ValueError(f"{source} was trained in another world than {given} gives: {'; '.join(clash)}")
    return dataclasses.replace(cfg, **{k: want[k] for k in want})
