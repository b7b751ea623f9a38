"""ROS 2 node: object pose in the robot base frame from a RealSense D435i (paper Sec. 4.3).

``ros2 run perception object_localizer --ros-args --params-file src/perception/config/perception.yaml``
(the workcell file; installed as ``share/perception/config/perception.yaml``)

Subscribes (realsense-ros default names, configurable):
    ``/camera/camera/color/image_raw``, ``/camera/camera/aligned_depth_to_color/image_raw``,
    ``/camera/camera/color/camera_info``.
Publishes:
    ``/klsac/object_pose`` (geometry_msgs/PoseStamped, ``base_frame``, stamp = image stamp),
    ``/klsac/object_marker`` (visualization_msgs/Marker, RViz cube),
    ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), ``~/camera_pose`` (PoseStamped,
    latched: the calibrated ``T_base_camera``);
    with ``publish_tf``: ``/tf_static`` (tf2_msgs/TFMessage, latched: ``base_frame ->
    camera_frame``, default ``camera_color_optical_frame``, from the marker calibration or
    the fixed extrinsic, re-sent on every re-calibration) and ``/tf`` (``base_frame ->
    object_frame``, default ``klsac_cube``, with each published pose's stamp).
Service:
    ``~/recalibrate`` (std_srvs/Trigger), same as setting the ``recalibrate`` parameter.

Bad input never raises out of a callback: each fault is a named condition of
:mod:`perception.status`, logged when it appears (then throttled), shown on /diagnostics,
and the frame is dropped without publishing.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from klsac_common.geometry import pose_to_transform, rotation_to_quaternion
from klsac_common.node_main import run_node
from klsac_common.params import declare_parameters
from perception.conversions import (
    CameraIntrinsics,
    camera_info_to_intrinsics,
    depth_to_metres,
    image_msg_to_numpy,
    to_grey,
)
from perception.errors import (
    CameraInfoError,
    ConversionError,
    DepthUnavailableError,
    MarkerNotFoundError,
    PerceptionError,
    UnsupportedEncodingError,
)
from perception.localization import CameraCalibrator, DepthConfig, ObjectLocalizer, ObjectPose
from perception.params import PARAMETERS
from perception.status import CONDITIONS, ConditionTracker
from perception.sync import StampSynchronizer

__all__ = ["ObjectLocalizerNode", "main"]

_INPUT_CONDITIONS = ("unsupported_encoding", "bad_image", "size_mismatch", "stale_input")
_FRAME_CONDITIONS = ("marker_lost", "depth_invalid", "processing_error")


def _stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _transform(stamp: Any, parent: str, child: str, T: np.ndarray) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent
    msg.child_frame_id = child
    tr = msg.transform.translation
    tr.x, tr.y, tr.z = (float(v) for v in T[:3, 3])
    q = rotation_to_quaternion(T[:3, :3])
    msg.transform.rotation.x, msg.transform.rotation.y = float(q[0]), float(q[1])
    msg.transform.rotation.z, msg.transform.rotation.w = float(q[2]), float(q[3])
    return msg


class ObjectLocalizerNode(Node):
    """ArUco + aligned depth -> object PoseStamped in the base frame."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("object_localizer", **kwargs)
        p = declare_parameters(self, PARAMETERS)
        self._p = p
        self._logger = self.get_logger()
        self._localizer = ObjectLocalizer(
            object_marker_id=int(p["object_marker_id"]),
            object_marker_size_m=float(p["object_marker_size_m"]),
            object_centre_offset_m=float(p["object_centre_offset_m"]),
            calibration_marker_id=int(p["calibration_marker_id"]),
            calibration_marker_size_m=float(p["calibration_marker_size_m"]),
            T_base_calibration_marker=pose_to_transform(p["calibration_marker_pose"]),
            dictionary=str(p["aruco_dictionary"]),
            corner_refinement=str(p["corner_refinement"]),
            orientation=str(p["orientation_mode"]),
            use_depth_normal=bool(p["use_depth_normal"]),
            depth=DepthConfig(
                shrink=float(p["depth_shrink"]),
                min_valid_depth_px=int(p["depth_min_valid_px"]),
                min_depth_m=float(p["depth_min_m"]),
                max_depth_m=float(p["depth_max_m"]),
            ),
        )
        self._calibrator = CameraCalibrator(int(p["calibration_frames"]), float(p["calibration_max_spread_m"]))
        self._T_base_camera: np.ndarray | None = None
        self._calibrated_at = float("-inf")
        if p["calibration_mode"] == "fixed":
            self._T_base_camera = pose_to_transform(p["camera_extrinsic"])
        self._recalibration_period_s = float(p["recalibration_period_s"])
        self._last_recalibrate_request = -math.inf
        self.recalibrations_refused = 0
        self._intr: CameraIntrinsics | None = None
        self._intr_by_size: dict[tuple[int, int], CameraIntrinsics] = {}
        self._sync: StampSynchronizer[Image, Image] = StampSynchronizer(
            float(p["sync_tolerance_s"]), int(p["sync_queue_size"])
        )
        self._status = ConditionTracker(float(p["log_throttle_s"]))
        self._started = time.monotonic()
        self._last_pair = float("nan")
        self._last_color = float("nan")
        self._last_depth = float("nan")
        self.frames_processed = 0
        self.poses_published = 0
        self.markers_seen = 0
        self.last_processing_ms = float("nan")
        self.last_pose: ObjectPose | None = None

        qos_in = QoSProfile(
            depth=int(p["input_queue_depth"]),
            reliability=ReliabilityPolicy.RELIABLE
            if p["input_reliability"] == "reliable"
            else ReliabilityPolicy.BEST_EFFORT,
        )
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pose_pub = self.create_publisher(PoseStamped, str(p["pose_topic"]), 10)
        self._marker_pub = self.create_publisher(Marker, str(p["marker_topic"]), 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._camera_pub = self.create_publisher(PoseStamped, "~/camera_pose", latched)
        self._tf_pub: Any = None
        self._tf_static_pub: Any = None
        self._tf_message: Any = None
        self._tf_state = "off"
        if p["publish_tf"]:
            try:  # in every ROS install; here built by the colcon workspace (src/tf2_msgs)
                from tf2_msgs.msg import TFMessage
            except ImportError as err:  # localise without tf rather than not at all
                self._tf_state = f"unavailable: {err}"
                self._logger.error(f"publish_tf: tf2_msgs is not importable ({err}): no /tf, /tf_static "
                                   "(install ros-jazzy-tf2-msgs or build the workspace's tf2_msgs)")
            else:
                self._tf_message, self._tf_state = TFMessage, "on"
                # the QoS of tf2_ros' TransformBroadcaster and StaticTransformBroadcaster
                self._tf_pub = self.create_publisher(TFMessage, "tf", QoSProfile(depth=100))
                self._tf_static_pub = self.create_publisher(TFMessage, "tf_static", latched)
        for msg_type, topic, cb in (
            (Image, str(p["color_topic"]), self._on_color),
            (Image, str(p["depth_topic"]), self._on_depth),
            (CameraInfo, str(p["camera_info_topic"]), self._on_info),
        ):
            events = SubscriptionEventCallbacks(incompatible_qos=self._qos_handler(topic))
            self.create_subscription(msg_type, topic, cb, qos_in, event_callbacks=events)
        self.create_service(Trigger, "~/recalibrate", self._on_recalibrate)
        self.create_timer(float(p["diagnostics_period_s"]), self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self._T_base_camera is not None:
            self._publish_camera_pose()
        self._logger.info(
            f"object_localizer: marker {p['object_marker_id']} -> {p['pose_topic']} in "
            f"'{p['base_frame']}', calibration '{p['calibration_mode']}', "
            f"ArUco API '{self._localizer.detector.api}'"
        )

    # -- condition reporting ---------------------------------------------------------------
    def _fault(self, name: str, detail: str) -> None:
        if self._status.raise_(name, detail):
            severity, text = CONDITIONS[name]
            # rclpy ties each logging call site to one severity: two separate calls.
            if severity >= 2:
                self._logger.error(f"{text}: {detail}")
            else:
                self._logger.warning(f"{text}: {detail}")

    def _ok(self, *names: str) -> None:
        for name in self._status.clear_all(names):
            self._logger.info(f"recovered: {CONDITIONS[name][1]}")

    # -- callbacks ---------------------------------------------------------------------------
    def _qos_handler(self, topic: str) -> Any:
        def on_incompatible(event: Any) -> None:
            self._fault(
                "incompatible_qos",
                f"{topic}: {event.total_count} incompatible publisher(s); this node subscribes "
                f"with input_reliability={self._p['input_reliability']!r}",
            )

        return on_incompatible

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            intr = camera_info_to_intrinsics(msg)
        except CameraInfoError as err:
            self._intr = None  # never localise with intrinsics we no longer trust
            self._intr_by_size.clear()
            self._fault("invalid_camera_info", str(err))
            return
        except Exception as err:  # noqa: BLE001 - malformed message must not kill the node
            self._intr = None
            self._intr_by_size.clear()
            self._fault("invalid_camera_info", repr(err))
            return
        self._intr = intr
        if intr.width > 0 and intr.height > 0:
            # per image size: frames already in flight when the resolution changes keep
            # their own intrinsics instead of being paired with the new camera_info
            self._intr_by_size[(intr.height, intr.width)] = intr
        self._ok("no_camera_info", "invalid_camera_info")

    def _on_color(self, msg: Image) -> None:
        self._last_color = time.monotonic()
        pair = self._sync.add_a(_stamp_s(msg.header.stamp), msg)
        if pair is not None:
            self._process(pair[1], pair[3])

    def _on_depth(self, msg: Image) -> None:
        self._last_depth = time.monotonic()
        pair = self._sync.add_b(_stamp_s(msg.header.stamp), msg)
        if pair is not None:
            self._process(pair[1], pair[3])

    def _process(self, color: Image, depth: Image) -> None:
        try:
            self._process_pair(color, depth)
        except Exception as err:  # noqa: BLE001 - a bug on one frame must not kill the node
            self._fault("processing_error", repr(err))

    def _decode(self, color: Image, depth: Image) -> tuple[np.ndarray, np.ndarray] | None:
        try:
            grey = to_grey(image_msg_to_numpy(color), color.encoding)
            depth_m = depth_to_metres(image_msg_to_numpy(depth), depth.encoding, float(self._p["depth_scale"]))
        except UnsupportedEncodingError as err:
            self._fault("unsupported_encoding", f"{err} (colour {color.encoding!r}, depth {depth.encoding!r})")
            return None
        except (ConversionError, TypeError, ValueError) as err:
            self._fault("bad_image", str(err))
            return None
        self._ok("unsupported_encoding", "bad_image")
        return grey, depth_m

    def _process_pair(self, color: Image, depth: Image) -> None:
        t0 = time.perf_counter()
        self._last_pair = time.monotonic()
        self._ok("stale_input")
        intr = self._intr
        if intr is None:
            if not self._status.conditions["invalid_camera_info"].active:
                self._fault("no_camera_info", f"waiting for {self._p['camera_info_topic']}")
            return
        decoded = self._decode(color, depth)
        if decoded is None:
            return
        grey, depth_m = decoded
        intr = self._intr_by_size.get((int(grey.shape[0]), int(grey.shape[1])), intr)
        sizes = {"colour": grey.shape[:2], "depth": depth_m.shape[:2]}
        if intr.width > 0 and intr.height > 0:
            sizes["camera_info"] = (intr.height, intr.width)
        if len(set(sizes.values())) > 1:
            self._fault("size_mismatch", ", ".join(f"{k} {w}x{h}" for k, (h, w) in sizes.items()))
            return
        self._ok("size_mismatch")
        self.frames_processed += 1
        detections = self._localizer.detect(grey)
        self._update_calibration(detections, depth_m, intr)
        if self._T_base_camera is None:
            return
        try:
            obj = self._localizer.locate_object(detections, depth_m, intr, self._T_base_camera)
        except MarkerNotFoundError as err:
            self._fault("marker_lost", str(err))
            return
        except DepthUnavailableError as err:
            self._fault("depth_invalid", str(err))
            return
        except PerceptionError as err:
            self._fault("processing_error", str(err))
            return
        if not np.all(np.isfinite(obj.T_base_object)):
            self._fault("processing_error", "non-finite object pose")
            return
        self._ok(*_FRAME_CONDITIONS)
        self.markers_seen += 1
        self.last_pose = obj
        self._publish_object(obj, color.header.stamp)
        self.last_processing_ms = 1000.0 * (time.perf_counter() - t0)

    def _update_calibration(self, detections: Any, depth_m: np.ndarray, intr: CameraIntrinsics) -> None:
        if self._p["calibration_mode"] != "marker":
            return
        now = time.monotonic()
        held = self._T_base_camera is not None
        if held and not (
            self._recalibration_period_s > 0 and now - self._calibrated_at >= self._recalibration_period_s
        ):
            return
        try:
            sample = self._localizer.calibration_sample(detections, depth_m, intr)
        except MarkerNotFoundError as err:
            if not held:
                self._fault("not_calibrated", str(err))
            return
        except PerceptionError as err:
            if not held:
                self._fault("calibration_failed", str(err))
            return
        if self._calibrator.add(sample):
            self._T_base_camera = self._calibrator.T_base_camera
            self._calibrated_at = now
            self._calibrator.reset()
            self._ok("not_calibrated", "calibration_failed")
            self._publish_camera_pose()
            t = self._T_base_camera[:3, 3] if self._T_base_camera is not None else np.zeros(3)
            self._logger.info(f"camera calibrated: T_base_camera t = {np.round(t, 4).tolist()}")
        elif not held:
            self._fault(
                "not_calibrated",
                f"averaging calibration: {self._calibrator.n_samples}/{self._calibrator.n_frames} frames",
            )

    def recalibrate(self) -> str:
        """Discard the marker calibration; the next ``calibration_frames`` frames re-estimate it."""
        if self._p["calibration_mode"] != "marker":
            return "calibration_mode is 'fixed': nothing to re-estimate"
        self._calibrator.reset()
        self._T_base_camera = None
        self._status.raise_("not_calibrated", "re-calibration requested")
        self._logger.info("re-calibration requested")
        return "calibration discarded; re-estimating"

    def _request_recalibration(self) -> tuple[bool, str]:
        """A recalibrate request from outside (service or parameter), at most one per
        ``recalibrate_min_interval_s``: a re-estimate takes ``calibration_frames`` frames, and
        repeated requests (anyone on the domain can send them) would keep the camera
        uncalibrated and the policy without an object pose."""
        now = time.monotonic()
        wait = float(self._p["recalibrate_min_interval_s"]) - (now - self._last_recalibrate_request)
        if wait > 0:
            self.recalibrations_refused += 1
            text = (f"refused: the last recalibrate request was less than {self._p['recalibrate_min_interval_s']:g} s "
                    f"ago (recalibrate_min_interval_s; {self.recalibrations_refused} refused)")
            self._logger.warning(text)
            return False, text
        self._last_recalibrate_request = now
        return self._p["calibration_mode"] == "marker", self.recalibrate()

    def _on_recalibrate(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self._request_recalibration()
        return response

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for param in params:
            if param.name == "recalibration_period_s" and float(param.value) < 0:
                return SetParametersResult(successful=False, reason="must be >= 0")
        for param in params:
            if param.name == "recalibrate" and bool(param.value):
                ok, text = self._request_recalibration()
                if not ok and text.startswith("refused"):
                    return SetParametersResult(successful=False, reason=text)
            elif param.name == "recalibration_period_s":
                self._recalibration_period_s = float(param.value)
        return SetParametersResult(successful=True)

    def _on_timer(self) -> None:
        now = time.monotonic()
        timeout = float(self._p["stale_timeout_s"])
        last = self._last_pair if np.isfinite(self._last_pair) else self._started
        if now - last > timeout:
            ages = {
                k: (f"{now - v:.1f} s ago" if np.isfinite(v) else "never")
                for k, v in (("colour", self._last_color), ("depth", self._last_depth))
            }
            self._fault("stale_input", f"no colour/depth pair for {now - last:.1f} s (colour {ages['colour']}, depth {ages['depth']})")
        self._diag_pub.publish(self.diagnostics())

    # -- output ------------------------------------------------------------------------------
    def diagnostics(self) -> DiagnosticArray:
        """Current status as a DiagnosticArray (one status, one key per active fault)."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus()
        st.name = f"{self.get_name()}: object localisation"
        st.hardware_id = str(self._p["color_topic"])
        active = self._status.active()
        level = self._status.level()
        if "stale_input" in active:
            level = max(level, int.from_bytes(DiagnosticStatus.STALE, "little"))
        st.level = level.to_bytes(1, "little")
        st.message = "; ".join(CONDITIONS[n][1] for n in active) if active else "object localised"
        values = {
            "calibrated": str(self._T_base_camera is not None),
            "calibration_mode": str(self._p["calibration_mode"]),
            "tf": self._tf_state,
            "aruco_api": self._localizer.detector.api,
            "frames_processed": str(self.frames_processed),
            "poses_published": str(self.poses_published),
            "detection_rate": f"{self.markers_seen / self.frames_processed:.3f}" if self.frames_processed else "n/a",
            "last_processing_ms": f"{self.last_processing_ms:.2f}",
            "sync_matched": str(self._sync.stats.matched),
            "sync_dropped_colour": str(self._sync.stats.dropped_a),
            "sync_dropped_depth": str(self._sync.stats.dropped_b),
        }
        for n in active:
            values[n] = self._status.conditions[n].detail
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr.status = [st]
        return arr

    def _publish_object(self, obj: ObjectPose, stamp: Any) -> None:
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = str(self._p["base_frame"])
        x, y, z = (float(v) for v in obj.T_base_object[:3, 3])
        qx, qy, qz, qw = (float(v) for v in rotation_to_quaternion(obj.T_base_object[:3, :3]))
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
        msg.pose.orientation.x, msg.pose.orientation.y = qx, qy
        msg.pose.orientation.z, msg.pose.orientation.w = qz, qw
        self._pose_pub.publish(msg)
        self.poses_published += 1
        m = Marker()
        m.header = msg.header
        m.ns = "klsac_object"
        m.id = 0
        m.type = Marker.CUBE
        m.action = Marker.ADD
        m.pose = msg.pose
        size = float(self._p["object_size_m"])
        m.scale.x = m.scale.y = m.scale.z = size
        m.color.r, m.color.g, m.color.b, m.color.a = 0.9, 0.2, 0.2, 0.8
        m.lifetime = Duration(seconds=float(self._p["marker_lifetime_s"])).to_msg()
        self._marker_pub.publish(m)
        if self._tf_pub is not None and self._p["object_frame"]:
            self._tf_pub.publish(self._tf_message(transforms=[
                _transform(stamp, str(self._p["base_frame"]), str(self._p["object_frame"]), obj.T_base_object)]))

    def _publish_camera_pose(self) -> None:
        T = self._T_base_camera
        if T is None:
            return
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = str(self._p["base_frame"])
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in T[:3, 3])
        q = rotation_to_quaternion(T[:3, :3])
        msg.pose.orientation.x, msg.pose.orientation.y = float(q[0]), float(q[1])
        msg.pose.orientation.z, msg.pose.orientation.w = float(q[2]), float(q[3])
        self._camera_pub.publish(msg)
        if self._tf_static_pub is not None and self._p["camera_frame"]:
            self._tf_static_pub.publish(self._tf_message(transforms=[
                _transform(msg.header.stamp, str(self._p["base_frame"]), str(self._p["camera_frame"]), T)]))

    @property
    def T_base_camera(self) -> np.ndarray | None:
        """The extrinsic in use (None before calibration)."""
        return None if self._T_base_camera is None else self._T_base_camera.copy()

    @property
    def status(self) -> ConditionTracker:
        return self._status


def main(args: list[str] | None = None) -> None:
    """Console entry point ``object_localizer`` (a bad parameter: one clear line, exit 2)."""
    run_node("object_localizer", ObjectLocalizerNode, args)


if __name__ == "__main__":
    main()
