"""Pure conversions between numpy and the messages of the UR driver and realsense-ros.

Nothing here needs a running ROS graph: the functions build or read message objects
(``sensor_msgs``, ``geometry_msgs``, ``std_msgs``, ``trajectory_msgs``) and are unit
tested without ``rclpy.init``. Both the sim bridge (which *is* the robot and the camera
in simulation) and the policy node (which talks to the real or simulated robot) use them,
so the two sides agree on joint naming, frames and encodings by construction.

Conventions
-----------
* Joints are looked up **by name**: the UR driver does not guarantee the order of
  ``/joint_states``. Internally every joint vector is in :data:`JOINT_NAMES` order.
* Large arrays go into messages as ``array.array`` / ``bytes`` (assigning numpy arrays to
  ``float64[]``/``uint8[]`` fields is ~500x slower in rclpy, see platform.md).
* Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``.
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TransformStamped
from numpy.typing import ArrayLike, NDArray
from sensor_msgs.msg import CameraInfo, Image, JointState

from klsac_common.geometry import rotation_to_quaternion
from ur5_sim_bridge.envs.kinematics import JOINT_NAMES

__all__ = [
    "COLOR_FRAME",
    "JOINT_NAMES",
    "CommandError",
    "JointNameError",
    "TrajectoryPoint",
    "camera_info_msg",
    "diagnostics_msg",
    "depth_image_msg",
    "depth_mm_image_msg",
    "duration_to_sec",
    "float64_array",
    "forward_command_positions",
    "image_msg",
    "interpolate_trajectory",
    "io_states_msg",
    "io_states_outputs",
    "ns_to_time",
    "joint_positions_by_name",
    "joint_state_msg",
    "matrix_to_pose",
    "pose_array_msg",
    "pose_array_positions",
    "pose_msg",
    "pose_position",
    "rgb_image_msg",
    "sec_to_duration",
    "sec_to_time",
    "stamp_to_ns",
    "time_to_sec",
    "trajectory_points",
    "transform_msg",
]

#: realsense-ros frame of the colour image and of the depth aligned to it.
COLOR_FRAME = "camera_color_optical_frame"


class JointNameError(ValueError):
    """A joint message lacks one of the wanted joints, names one twice or names unknown ones."""


class CommandError(ValueError):
    """A controller command (forward position / trajectory) is malformed."""


# --------------------------------------------------------------------------- time


def sec_to_time(sec: float) -> Time:
    """``builtin_interfaces/Time`` from seconds (>= 0)."""
    ns = int(round(sec * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# Per-step records (task status, the policy's JointIncrement) are read by evaluators and
# bags that must see every one. Fast DDS repairs a lost sample only on the writer's next
# heartbeat (every 3 s by default) and only while the sample is still in the writer's
# KEEP_LAST history: at depth 10 a lock-step run writes more than 10 records in 3 s, so a
# sample lost under load is gone for good. 1,000 covers the heartbeat window at any rate
# the nodes reach (a few hundred steps/s) for a few hundred kB.
RECORD_DEPTH = 1000


def record_qos(history: bool = False) -> Any:
    """Reliable KEEP_LAST(:data:`RECORD_DEPTH`) QoS of the per-step record topics.

    Writers (:func:`record_writer_qos`) keep their last :data:`RECORD_DEPTH` records
    TRANSIENT_LOCAL: DDS discovery is not symmetric, and a writer that matches a reader a
    second after the reader matched it would otherwise drop that second's records for the
    reader (an evaluator under load lost the first 9 of 20 steps of its first episode that
    way). ``history=True`` is for readers that pair records by stamp and want that history
    (the evaluator); the default VOLATILE reader sees only what is written after it joined,
    and matches either writer.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if history else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def record_writer_qos() -> Any:
    """The writers' side of :func:`record_qos`: TRANSIENT_LOCAL, so both kinds of reader match."""
    return record_qos(history=True)


def ns_to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` from integer nanoseconds (exact)."""
    return Time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def time_to_sec(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (or anything with ``sec``/``nanosec``)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def stamp_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a stamp: exact, so it can be used as a pairing key."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def sec_to_duration(sec: float) -> Duration:
    """``builtin_interfaces/Duration`` from seconds (>= 0)."""
    ns = max(0, int(math.ceil(sec * 1e9)))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def duration_to_sec(duration: Any) -> float:
    """Seconds of a ``builtin_interfaces/Duration``."""
    return float(duration.sec) + 1e-9 * float(duration.nanosec)


# --------------------------------------------------------------------------- arrays


def float64_array(values: ArrayLike) -> array.array:
    """``array.array('d')`` view-copy of ``values``: the fast way into ``float64[]`` fields."""
    arr = np.ascontiguousarray(values, dtype=np.float64).ravel()
    return array.array("d", arr.tobytes())


# --------------------------------------------------------------------------- joints


def joint_state_msg(
    positions: ArrayLike,
    stamp: Time,
    velocities: ArrayLike | None = None,
    efforts: ArrayLike | None = None,
    names: Sequence[str] = JOINT_NAMES,
) -> JointState:
    """``sensor_msgs/JointState`` in the UR driver's layout (names + positions [+ vel, effort])."""
    q = np.asarray(positions, dtype=np.float64).ravel()
    if q.shape[0] != len(names):
        raise ValueError(f"{len(names)} joint names but {q.shape[0]} positions")
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = float64_array(q)
    msg.velocity = float64_array(np.zeros_like(q) if velocities is None else velocities)
    msg.effort = float64_array(np.zeros_like(q) if efforts is None else efforts)
    return msg


def joint_positions_by_name(
    names: Sequence[str],
    positions: Sequence[float],
    wanted: Sequence[str] = JOINT_NAMES,
    allow_extra: bool = True,
) -> NDArray[np.float64]:
    """Pick ``wanted`` joints out of a (name, position) list, in ``wanted`` order.

    Args:
        names: joint names of the message (any order).
        positions: positions parallel to ``names``.
        wanted: joints to return, in this order.
        allow_extra: accept names that are not wanted (e.g. a gripper joint in the same
            ``/joint_states``); when False they raise.

    Raises:
        JointNameError: lengths differ, a name repeats, a wanted joint is missing, or (with
            ``allow_extra=False``) an unknown name is present.
    """
    names = list(names)
    if len(names) != len(positions):
        raise JointNameError(f"{len(names)} names but {len(positions)} positions")
    if len(set(names)) != len(names):
        raise JointNameError(f"duplicate joint names in {names}")
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in wanted if n not in index]
    if missing:
        raise JointNameError(f"missing joints {missing} (got {names})")
    if not allow_extra:
        extra = [n for n in names if n not in set(wanted)]
        if extra:
            raise JointNameError(f"unknown joints {extra}")
    pos = np.asarray(positions, dtype=np.float64)
    return pos[[index[n] for n in wanted]]


def forward_command_positions(data: Sequence[float], n_joints: int = len(JOINT_NAMES)) -> NDArray[np.float64]:
    """Absolute positions of a ``/forward_position_controller/commands`` message.

    Raises:
        CommandError: wrong length (the UR driver drops such messages) or non-finite values.
    """
    q = np.asarray(data, dtype=np.float64).ravel()
    if q.shape[0] != n_joints:
        raise CommandError(f"forward command has {q.shape[0]} values, expected {n_joints}")
    if not np.all(np.isfinite(q)):
        raise CommandError("forward command contains NaN/inf")
    return q


@dataclass(frozen=True)
class TrajectoryPoint:
    """One point of a ``JointTrajectory``, positions in :data:`JOINT_NAMES` order."""

    time_from_start: float
    positions: NDArray[np.float64]


def trajectory_points(msg: Any, wanted: Sequence[str] = JOINT_NAMES) -> list[TrajectoryPoint]:
    """Points of a ``trajectory_msgs/JointTrajectory``, reordered to ``wanted``.

    All ``wanted`` joints must be named (the scaled JTC of the UR driver rejects partial
    goals by default) and no other joint; times must increase strictly.

    Raises:
        CommandError: unknown/missing/duplicate joint names, empty trajectory, wrong
            point sizes, non-finite positions or non-increasing times.
    """
    names = list(msg.joint_names)
    if len(set(names)) != len(names):
        raise CommandError(f"duplicate joint names {names}")
    unknown = [n for n in names if n not in set(wanted)]
    if unknown:
        raise CommandError(f"unknown joints {unknown}")
    missing = [n for n in wanted if n not in set(names)]
    if missing:
        raise CommandError(f"trajectory misses joints {missing}")
    if len(msg.points) == 0:
        raise CommandError("trajectory has no points")
    order = [names.index(n) for n in wanted]
    out: list[TrajectoryPoint] = []
    last_t = -math.inf
    for k, point in enumerate(msg.points):
        pos = np.asarray(point.positions, dtype=np.float64)
        if pos.shape[0] != len(names):
            raise CommandError(f"point {k} has {pos.shape[0]} positions for {len(names)} joints")
        if not np.all(np.isfinite(pos)):
            raise CommandError(f"point {k} contains NaN/inf")
        t = duration_to_sec(point.time_from_start)
        if t <= last_t:
            raise CommandError(f"point {k}: time_from_start {t} does not increase")
        last_t = t
        out.append(TrajectoryPoint(t, pos[order]))
    return out


def interpolate_trajectory(
    start: ArrayLike, points: Sequence[TrajectoryPoint], t: float
) -> NDArray[np.float64]:
    """Linear interpolation of a trajectory that starts at ``start`` at ``t = 0``.

    Before the first point the motion goes linearly from ``start``; after the last point the
    last positions hold.
    """
    q_prev = np.asarray(start, dtype=np.float64)
    t_prev = 0.0
    for point in points:
        if t < point.time_from_start:
            span = point.time_from_start - t_prev
            alpha = 1.0 if span <= 0 else max(0.0, (t - t_prev) / span)
            return q_prev + alpha * (point.positions - q_prev)
        q_prev, t_prev = point.positions, point.time_from_start
    return np.array(q_prev, dtype=np.float64)


# --------------------------------------------------------------------------- poses


def _fill_pose(pose: Pose, position: ArrayLike, quat_xyzw: ArrayLike | None) -> Pose:
    p = np.asarray(position, dtype=np.float64).ravel()
    pose.position.x, pose.position.y, pose.position.z = float(p[0]), float(p[1]), float(p[2])
    q = (0.0, 0.0, 0.0, 1.0) if quat_xyzw is None else np.asarray(quat_xyzw, dtype=np.float64).ravel()
    pose.orientation.x, pose.orientation.y = float(q[0]), float(q[1])
    pose.orientation.z, pose.orientation.w = float(q[2]), float(q[3])
    return pose


def pose_msg(position: ArrayLike, stamp: Time, frame_id: str, quat_xyzw: ArrayLike | None = None) -> PoseStamped:
    """``geometry_msgs/PoseStamped`` from a position and an optional quaternion."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    _fill_pose(msg.pose, position, quat_xyzw)
    return msg


def matrix_to_pose(transform: ArrayLike, stamp: Time, frame_id: str) -> PoseStamped:
    """``PoseStamped`` of a 4x4 homogeneous transform."""
    t = np.asarray(transform, dtype=np.float64).reshape(4, 4)
    return pose_msg(t[:3, 3], stamp, frame_id, rotation_to_quaternion(t[:3, :3]))


def transform_msg(parent: str, child: str, transform: ArrayLike, stamp: Time) -> TransformStamped:
    """``geometry_msgs/TransformStamped`` (a ``/tf`` entry): ``child``'s pose in ``parent``, 4x4."""
    t = np.asarray(transform, dtype=np.float64).reshape(4, 4)
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent
    msg.child_frame_id = child
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
        float(v) for v in t[:3, 3])
    q = rotation_to_quaternion(t[:3, :3])
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return msg


def pose_array_msg(positions: ArrayLike, stamp: Time, frame_id: str) -> PoseArray:
    """``geometry_msgs/PoseArray`` of points (identity orientation), shape (n, 3)."""
    msg = PoseArray()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for p in np.asarray(positions, dtype=np.float64).reshape(-1, 3):
        msg.poses.append(_fill_pose(Pose(), p, None))
    return msg


def pose_position(pose: Any) -> NDArray[np.float64]:
    """``[x, y, z]`` of a ``geometry_msgs/Pose`` (or of a ``PoseStamped``'s pose)."""
    p = pose.pose.position if hasattr(pose, "pose") else pose.position
    return np.array([p.x, p.y, p.z], dtype=np.float64)


def pose_array_positions(msg: Any) -> NDArray[np.float64]:
    """Positions of a ``PoseArray`` as an (n, 3) array."""
    return np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- camera


def image_msg(data: bytes, height: int, width: int, encoding: str, step: int, stamp: Time, frame_id: str) -> Image:
    """``sensor_msgs/Image`` around raw bytes (little-endian)."""
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(height), int(width)
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(step)
    msg.data = data
    return msg


def rgb_image_msg(rgb: NDArray[np.uint8], stamp: Time, frame_id: str = COLOR_FRAME) -> Image:
    """``rgb8`` image (realsense-ros colour stream) from an (H, W, 3) uint8 array."""
    arr = np.ascontiguousarray(rgb, dtype=np.uint8)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"rgb image must be (H, W, 3), got {arr.shape}")
    h, w = arr.shape[:2]
    return image_msg(arr.tobytes(), h, w, "rgb8", 3 * w, stamp, frame_id)


def depth_image_msg(depth_m: NDArray[np.floating], stamp: Time, frame_id: str = COLOR_FRAME) -> Image:
    """``16UC1`` depth in millimetres (realsense-ros aligned depth) from metres.

    Non-finite or non-positive depths and depths beyond 65.535 m become 0 (= no data, as
    the RealSense driver reports holes).
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth image must be (H, W), got {d.shape}")
    mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0.0)
    mm = np.where(mm > 65535, 0, mm).astype("<u2")
    h, w = d.shape
    return image_msg(mm.tobytes(), h, w, "16UC1", 2 * w, stamp, frame_id)


def depth_mm_image_msg(depth_mm: NDArray[np.uint16], stamp: Time, frame_id: str = COLOR_FRAME) -> Image:
    """``16UC1`` image from depth already in millimetres (uint16, 0 = no data)."""
    d = np.ascontiguousarray(depth_mm, dtype="<u2")
    if d.ndim != 2:
        raise ValueError(f"depth image must be (H, W), got {d.shape}")
    h, w = d.shape
    return image_msg(d.tobytes(), h, w, "16UC1", 2 * w, stamp, frame_id)


def camera_info_msg(k: ArrayLike, width: int, height: int, stamp: Time, frame_id: str = COLOR_FRAME) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` of an undistorted pinhole camera with intrinsics ``k`` (3x3)."""
    kk = np.asarray(k, dtype=np.float64).reshape(3, 3)
    msg = CameraInfo()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = kk.ravel().tolist()
    msg.r = np.eye(3).ravel().tolist()
    p = np.zeros((3, 4))
    p[:, :3] = kk
    msg.p = p.ravel().tolist()
    return msg


# --------------------------------------------------------------------------- parameters


def _diag_fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def diagnostics_msg(
    array_type: Any,
    status_type: Any,
    key_value_type: Any,
    name: str,
    hardware_id: str,
    values: Mapping[str, Any],
    level: int = 0,
    message: str = "",
    stamp: Any | None = None,
) -> Any:
    """One ``diagnostic_msgs/DiagnosticArray`` holding one status with ``values`` as key/values.

    ``level`` is ``DiagnosticStatus.OK`` (0), ``WARN`` (1) or ``ERROR`` (2).
    """
    status = status_type()
    status.level = bytes([int(level)])
    status.name = name
    status.hardware_id = hardware_id
    status.message = message
    status.values = [key_value_type(key=str(k), value=_diag_fmt(v)) for k, v in values.items()]
    out = array_type()
    if stamp is not None:
        out.header.stamp = stamp
    out.status = [status]
    return out


def io_states_outputs(msg: Any) -> tuple[dict[int, bool], dict[int, float]]:
    """The outputs of a ``ur_msgs/msg/IOStates``: ``({pin: level}, {pin: value})`` of
    ``digital_out_states`` and ``analog_out_states``.

    Raises:
        ValueError: a pin listed twice, or a non-finite analog value (the field is named).
    """
    digital: dict[int, bool] = {}
    for d in msg.digital_out_states:
        if int(d.pin) in digital:
            raise ValueError(f"digital_out_states: pin {int(d.pin)} listed twice")
        digital[int(d.pin)] = bool(d.state)
    analog: dict[int, float] = {}
    for a in msg.analog_out_states:
        value = float(a.state)
        if int(a.pin) in analog:
            raise ValueError(f"analog_out_states: pin {int(a.pin)} listed twice")
        if not math.isfinite(value):
            raise ValueError(f"analog_out_states: pin {int(a.pin)} state is not finite ({value})")
        analog[int(a.pin)] = value
    return digital, analog


def io_states_msg(states_type: Any, digital_type: Any, analog_type: Any, digital_out: Sequence[bool],
                  analog_out: Sequence[float]) -> Any:
    """``ur_msgs/msg/IOStates`` as the UR driver's io_and_status_controller fills it: one
    ``Digital`` per output and input (pins 0-17; the simulated inputs are all low), two
    ``Analog`` outputs and inputs (domain ``VOLTAGE``), no flags. The message types are
    passed in (``ur_msgs`` is imported only by the nodes that use it)."""
    msg = states_type()
    msg.digital_out_states = [digital_type(pin=i, state=bool(v)) for i, v in enumerate(digital_out)]
    msg.digital_in_states = [digital_type(pin=i, state=False) for i in range(len(digital_out))]
    voltage = analog_type.VOLTAGE
    msg.analog_out_states = [analog_type(pin=i, domain=voltage, state=float(v)) for i, v in enumerate(analog_out)]
    msg.analog_in_states = [analog_type(pin=i, domain=voltage, state=0.0) for i in range(len(analog_out))]
    return msg
