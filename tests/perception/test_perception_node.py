"""object_localizer node in-process: good path over real topics, and every bad-input case.

Bad-input cases call the subscription callbacks directly (deterministic, no timing) and
check: nothing published, the named condition active, exactly one log line for repeated
faults, and a good frame afterwards still produces a pose (the node keeps running).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from perception_testutils import camera_info_msg, image_msg, pose_list, random_domain_id

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from klsac_common.geometry import make_transform  # noqa: E402
from perception.object_localizer_node import ObjectLocalizerNode  # noqa: E402
from perception.synthetic import SyntheticScene, render  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def context() -> Iterator[Any]:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=random_domain_id())
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Frames:
    """Synthetic frames of one scene, as messages."""

    def __init__(self, scene: SyntheticScene) -> None:
        self.scene = scene
        bgr, self.depth_mm = render(scene)
        self.rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        self.info = camera_info_msg(scene.K, scene.width, scene.height)

    def color(self, t: float, **kw: Any) -> Any:
        return image_msg(self.rgb, "rgb8", t, **kw)

    def depth(self, t: float, depth_mm: np.ndarray | None = None) -> Any:
        return image_msg(self.depth_mm if depth_mm is None else depth_mm, "16UC1", t)


@pytest.fixture(scope="module")
def frames() -> Frames:
    scene = SyntheticScene()
    scene.T_base_cube = SyntheticScene.cube_pose(0.47, 0.15, 0.6)
    return Frames(scene)


class LogRecorder:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def _rec(self, level: str) -> Callable[[str], None]:
        return lambda msg, **_: self.lines.append((level, msg))

    def __getattr__(self, name: str) -> Callable[[str], None]:
        return self._rec(name)

    def count(self, text: str) -> int:
        return sum(text in m for _, m in self.lines)


def _overrides(scene: SyntheticScene, **extra: Any) -> list[Parameter]:
    values: dict[str, Any] = {
        "object_marker_id": scene.object_marker_id,
        "object_marker_size_m": scene.object_marker_size,
        "calibration_marker_id": scene.calibration_marker_id,
        "calibration_marker_size_m": scene.calibration_marker_size,
        "calibration_marker_pose": pose_list(scene.T_base_calibration_marker),
        "calibration_frames": 3,
    }
    values.update(extra)
    return [Parameter(k, value=v) for k, v in values.items()]


@pytest.fixture
def make_node(context: Any, frames: Frames) -> Iterator[Callable[..., ObjectLocalizerNode]]:
    nodes: list[ObjectLocalizerNode] = []

    def factory(real_logger: bool = False, **extra: Any) -> ObjectLocalizerNode:
        node = ObjectLocalizerNode(context=context, parameter_overrides=_overrides(frames.scene, **extra))
        if not real_logger:
            node._logger = LogRecorder()  # type: ignore[assignment]
        nodes.append(node)
        return node

    yield factory
    for n in nodes:
        n.destroy_node()


def _feed(node: ObjectLocalizerNode, frames: Frames, t: float, color: Any = None, depth: Any = None) -> None:
    node._on_color(frames.color(t) if color is None else color)
    node._on_depth(frames.depth(t) if depth is None else depth)


def _calibrated(node: ObjectLocalizerNode, frames: Frames) -> ObjectLocalizerNode:
    node._on_info(frames.info)
    for k in range(3):
        _feed(node, frames, 100.0 + k)
    assert node.T_base_camera is not None
    return node


def _pos_err_mm(node: ObjectLocalizerNode, frames: Frames) -> float:
    assert node.last_pose is not None
    return 1000 * float(np.linalg.norm(node.last_pose.position - frames.scene.T_base_cube[:3, 3]))


# -- good path over real topics --------------------------------------------------------------
def test_publishes_pose_marker_and_diagnostics_over_topics(context: Any, make_node: Any, frames: Frames) -> None:
    node = make_node(diagnostics_period_s=0.1)
    feeder = rclpy.create_node("feeder", context=context)
    got: dict[str, list[Any]] = {"pose": [], "marker": [], "diag": []}
    feeder.create_subscription(PoseStamped, "/klsac/object_pose", got["pose"].append, 10)
    feeder.create_subscription(Marker, "/klsac/object_marker", got["marker"].append, 10)
    feeder.create_subscription(DiagnosticArray, "/diagnostics", got["diag"].append, 10)
    pub_c = feeder.create_publisher(type(frames.color(0.0)), "/camera/camera/color/image_raw", 10)
    pub_d = feeder.create_publisher(type(frames.color(0.0)), "/camera/camera/aligned_depth_to_color/image_raw", 10)
    pub_i = feeder.create_publisher(type(frames.info), "/camera/camera/color/camera_info", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(feeder)
    try:
        deadline = time.monotonic() + 20.0
        k = 0
        while time.monotonic() < deadline and len(got["pose"]) < 3:
            t = 1000.0 + 0.1 * k
            pub_i.publish(frames.info)
            pub_c.publish(frames.color(t))
            pub_d.publish(frames.depth(t))
            k += 1
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
        assert len(got["pose"]) >= 3, node.status.active()
        pose = got["pose"][-1]
        assert pose.header.frame_id == "base_link"
        stamp = pose.header.stamp.sec + 1e-9 * pose.header.stamp.nanosec
        assert round((stamp - 1000.0) / 0.1, 6) == round((stamp - 1000.0) / 0.1)  # an image stamp
        p = np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])
        assert 1000 * np.linalg.norm(p - frames.scene.T_base_cube[:3, 3]) < 3.0
        q = pose.pose.orientation
        assert abs(q.x) < 1e-9 and abs(q.y) < 1e-9  # yaw_only
        assert got["marker"] and got["marker"][-1].type == Marker.CUBE
        assert got["marker"][-1].scale.x == pytest.approx(0.04)
        diag = got["diag"][-1].status[0]
        assert diag.level == DiagnosticStatus.OK, diag.message
        keys = {kv.key: kv.value for kv in diag.values}
        assert keys["calibrated"] == "True" and keys["aruco_api"] == "detector"
    finally:
        ex.shutdown()
        feeder.destroy_node()


# -- bad input: one test per condition ------------------------------------------------------
def test_no_camera_info_yet(make_node: Any, frames: Frames) -> None:
    node = make_node()
    for k in range(5):
        _feed(node, frames, float(k))
    assert node.poses_published == 0 and node.frames_processed == 0
    assert "no_camera_info" in node.status.active()
    assert node._logger.count("no valid camera_info") == 1  # once, not once per frame
    _calibrated(node, frames)
    assert node.poses_published >= 1 and "no_camera_info" not in node.status.active()


@pytest.mark.parametrize(
    "k", [[float("nan")] * 9, [0.0] * 9, [615.0, 0, 319.5, 0, float("nan"), 239.5, 0, 0, 1]],
    ids=["all_nan", "zeros", "nan_fy"],
)
def test_nan_or_zero_camera_info(make_node: Any, frames: Frames, k: list[float]) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    bad = camera_info_msg(frames.scene.K, frames.scene.width, frames.scene.height)
    bad.k = k
    for j in range(5):
        node._on_info(bad)
        _feed(node, frames, 200.0 + j)
    assert node.poses_published == published  # stale intrinsics are not used
    assert "invalid_camera_info" in node.status.active()
    assert node._logger.count("camera_info invalid") == 1
    node._on_info(frames.info)
    _feed(node, frames, 300.0)
    assert node.poses_published == published + 1 and node.status.active() == []


@pytest.mark.parametrize("which", ["color", "depth"])
def test_unsupported_encoding(make_node: Any, frames: Frames, which: str) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    for j in range(5):
        t = 200.0 + j
        if which == "color":
            c = frames.color(t)
            c.encoding = "yuv422"
            _feed(node, frames, t, color=c)
        else:
            d = frames.depth(t)
            d.encoding = "mono16"
            _feed(node, frames, t, depth=d)
    assert node.poses_published == published
    assert node.status.active() == ["unsupported_encoding"]
    assert node._logger.count("unsupported image encoding") == 1
    _feed(node, frames, 300.0)
    assert node.poses_published == published + 1 and node._logger.count("recovered") >= 1


def test_malformed_image(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    c = frames.color(200.0)
    c.data = bytes(c.data)[:1000]
    _feed(node, frames, 200.0, color=c)
    assert node.poses_published == published and node.status.active() == ["bad_image"]


def test_size_mismatch(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    small = frames.depth_mm[::2, ::2].copy()
    for j in range(5):
        _feed(node, frames, 200.0 + j, depth=frames.depth(200.0 + j, small))
    assert node.poses_published == published and node.status.active() == ["size_mismatch"]
    assert node._logger.count("sizes differ") == 1
    # issue 16 #8: a camera_info of another resolution arrives (the camera switches):
    # frames still of the old size keep their own intrinsics, never the new ones
    info = camera_info_msg(frames.scene.K * [[0.5], [0.5], [1]], 320, 240)
    node._on_info(info)
    _feed(node, frames, 300.0)
    assert node.poses_published == published + 1 and "size_mismatch" not in node.status.active()
    # no camera_info of the frames' size at all: refused
    fresh = make_node()
    fresh._on_info(info)
    before = fresh.poses_published
    for j in range(3):
        _feed(fresh, frames, 400.0 + j)
    assert fresh.poses_published == before and "size_mismatch" in fresh.status.active()


def test_all_depth_invalid_at_marker(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    holed = frames.depth_mm.copy()
    det = node._localizer.detect(frames.rgb[:, :, ::-1])[frames.scene.object_marker_id]
    (x0, y0), (x1, y1) = det.corners.min(axis=0).astype(int) - 3, det.corners.max(axis=0).astype(int) + 3
    holed[y0:y1, x0:x1] = 0
    for j in range(5):
        _feed(node, frames, 200.0 + j, depth=frames.depth(200.0 + j, holed))
    assert node.poses_published == published and node.status.active() == ["depth_invalid"]
    assert node._logger.count("no valid depth") == 1
    all_zero = np.zeros_like(frames.depth_mm)
    _feed(node, frames, 300.0, depth=frames.depth(300.0, all_zero))
    assert node.poses_published == published


def test_no_marker(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(), frames)
    published = node.poses_published
    blank = np.full_like(frames.rgb, 110)
    for j in range(5):
        _feed(node, frames, 200.0 + j, color=image_msg(blank, "rgb8", 200.0 + j))
    assert node.poses_published == published and node.status.active() == ["marker_lost"]
    assert node._logger.count("object marker not detected") == 1
    assert node.T_base_camera is not None  # the held calibration survives


def test_not_calibrated_without_calibration_marker(make_node: Any, frames: Frames) -> None:
    node = make_node()
    node._on_info(frames.info)
    scene = SyntheticScene(T_base_cube=frames.scene.T_base_cube)
    scene.T_base_calibration_marker = make_transform(np.eye(3), [3.0, 3.0, 0.0])  # out of view
    bgr, _ = render(scene)
    for j in range(5):
        _feed(node, frames, float(j), color=image_msg(np.ascontiguousarray(bgr[:, :, ::-1]), "rgb8", float(j)))
    assert node.poses_published == 0 and node.status.active() == ["not_calibrated"]
    assert node._logger.count("camera not calibrated") == 1


def test_stamps_outside_tolerance_are_not_paired(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(sync_tolerance_s=0.005), frames)
    published = node.poses_published
    node._on_color(frames.color(500.0))
    node._on_depth(frames.depth(500.02))
    assert node.poses_published == published


def test_stale_input_on_diagnostics(context: Any, make_node: Any) -> None:
    node = make_node(stale_timeout_s=0.2, diagnostics_period_s=0.05)
    probe = rclpy.create_node("probe", context=context)
    got: list[Any] = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (got and got[-1].status[0].level == DiagnosticStatus.STALE):
            ex.spin_once(timeout_sec=0.05)
        st = got[-1].status[0]
        assert st.level == DiagnosticStatus.STALE
        keys = {kv.key: kv.value for kv in st.values}
        assert "stale_input" in keys and "colour never" in keys["stale_input"]
        assert node._logger.count("no synchronised colour/depth pair") == 1
    finally:
        ex.shutdown()
        probe.destroy_node()


def test_processing_error_is_contained(make_node: Any, frames: Frames, monkeypatch: Any) -> None:
    node = _calibrated(make_node(), frames)

    def boom(*_: Any) -> None:
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(node._localizer, "locate_object", boom)
    _feed(node, frames, 200.0)
    assert node.status.active() == ["processing_error"]


# -- calibration modes ------------------------------------------------------------------------
def test_fixed_extrinsic_needs_no_calibration_marker(make_node: Any, frames: Frames) -> None:
    node = make_node(calibration_mode="fixed", camera_extrinsic=pose_list(frames.scene.T_base_camera))
    node._on_info(frames.info)
    _feed(node, frames, 1.0)
    assert node.poses_published == 1 and _pos_err_mm(node, frames) < 3.0


def test_recalibrate_parameter_and_period(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(), frames)
    node.set_parameters([Parameter("recalibrate", value=True)])
    assert node.T_base_camera is None
    published = node.poses_published
    _feed(node, frames, 200.0)
    assert node.poses_published == published and "not_calibrated" in node.status.active()
    for j in range(1, 3):
        _feed(node, frames, 200.0 + j)
    assert node.T_base_camera is not None and node.poses_published == published + 1
    res = node.set_parameters([Parameter("recalibration_period_s", value=-1.0)])
    assert not res[0].successful
    node.set_parameters([Parameter("recalibration_period_s", value=1e-6)])
    before = node.T_base_camera
    _feed(node, frames, 300.0)  # periodic re-calibration keeps publishing with the old one
    assert node.T_base_camera is not None and node.poses_published == published + 2
    np.testing.assert_array_equal(node.T_base_camera, before)


def test_recalibrate_requests_are_rate_limited(make_node: Any, frames: Frames) -> None:
    """Issue 16 #9: anyone on the domain can ask for a re-calibration; a second request
    within recalibrate_min_interval_s is refused (service and parameter alike) and the
    calibration is kept; after the interval a request is served again."""
    from std_srvs.srv import Trigger

    node = _calibrated(make_node(recalibrate_min_interval_s=0.4), frames)
    first = node._on_recalibrate(Trigger.Request(), Trigger.Response())
    assert first.success and node.T_base_camera is None
    for j in range(3):
        _feed(node, frames, 400.0 + j)
    assert node.T_base_camera is not None
    calibrated = node.T_base_camera.copy()
    second = node._on_recalibrate(Trigger.Request(), Trigger.Response())
    assert not second.success and second.message.startswith("refused") and "recalibrate_min_interval_s" in second.message
    res = node.set_parameters([Parameter("recalibrate", value=True)])
    assert not res[0].successful and "refused" in res[0].reason
    np.testing.assert_array_equal(node.T_base_camera, calibrated)  # both refusals kept it
    assert node.recalibrations_refused == 2
    time.sleep(0.45)
    assert node.set_parameters([Parameter("recalibrate", value=True)])[0].successful
    assert node.T_base_camera is None


def test_calibration_averages_and_full_orientation(make_node: Any, frames: Frames) -> None:
    node = _calibrated(make_node(orientation_mode="full", object_centre_offset_m=0.0), frames)
    assert node.T_base_camera is not None
    assert 1000 * np.linalg.norm(node.T_base_camera[:3, 3] - frames.scene.T_base_camera[:3, 3]) < 2.0
    top = frames.scene.T_base_cube[:3, 3] + [0, 0, 0.02]
    assert node.last_pose is not None
    assert 1000 * np.linalg.norm(node.last_pose.position - top) < 3.0


def test_invalid_choice_parameter_is_rejected(context: Any, frames: Frames) -> None:
    with pytest.raises(ValueError):
        ObjectLocalizerNode(context=context, parameter_overrides=_overrides(frames.scene, calibration_mode="guess"))


def test_real_rclpy_logger_mixed_severities(make_node: Any, frames: Frames) -> None:
    """rclpy binds a logging call site to one severity: error- and warning-level faults in
    turn must not turn into processing errors."""
    node = _calibrated(make_node(real_logger=True), frames)
    published = node.poses_published
    small = frames.depth_mm[::2, ::2].copy()
    blank = image_msg(np.full_like(frames.rgb, 110), "rgb8", 0.0)
    for j in range(3):
        _feed(node, frames, 200.0 + j, depth=frames.depth(200.0 + j, small))  # ERROR level
        blank.header.stamp.sec = 300 + j
        _feed(node, frames, 300.0 + j, color=blank)  # WARN level
    assert not node.status.conditions["processing_error"].total
    _feed(node, frames, 400.0)
    assert node.poses_published == published + 1


def test_incompatible_qos_publisher_is_reported(context: Any, make_node: Any, frames: Frames) -> None:
    from rclpy.qos import qos_profile_sensor_data

    node = make_node(input_reliability="reliable")
    other = rclpy.create_node("best_effort_camera", context=context)
    other.create_publisher(type(frames.color(0.0)), "/camera/camera/color/image_raw", qos_profile_sensor_data)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(other)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and "incompatible_qos" not in node.status.active():
            ex.spin_once(timeout_sec=0.05)
        assert "incompatible_qos" in node.status.active()
        assert node._logger.count("input_reliability") == 1
    finally:
        ex.shutdown()
        other.destroy_node()
