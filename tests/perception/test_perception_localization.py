"""Camera extrinsics and object pose on synthetic frames with exact ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from perception_testutils import LegacyArucoShim, yaw_error_deg

from klsac_common.geometry import (
    make_transform,
    quaternion_to_rotation,
    rotation_about_z,
    rotation_angle,
)
from perception.conversions import CameraIntrinsics, depth_to_metres
from perception.errors import DepthUnavailableError, MarkerNotFoundError
from perception.localization import (
    CameraCalibrator,
    ObjectLocalizer,
    align_z_axis,
    camera_pose_from_marker,
    deproject,
    estimate_marker_pose,
)
from perception.synthetic import SyntheticScene, render


def _localizer(scene: SyntheticScene, **kw: object) -> ObjectLocalizer:
    return ObjectLocalizer(
        object_marker_id=scene.object_marker_id,
        object_marker_size_m=scene.object_marker_size,
        object_centre_offset_m=scene.cube_size / 2,
        calibration_marker_id=scene.calibration_marker_id,
        calibration_marker_size_m=scene.calibration_marker_size,
        T_base_calibration_marker=scene.T_base_calibration_marker,
        **kw,  # type: ignore[arg-type]
    )


def _random_scene(rng: np.random.Generator) -> tuple[SyntheticScene, float]:
    scene = SyntheticScene()
    x, y = rng.uniform(0.36, 0.58), rng.uniform(-0.04, 0.26)  # the sim's object region
    yaw = float(rng.uniform(-np.pi, np.pi))
    scene.T_base_cube = SyntheticScene.cube_pose(x, y, yaw)
    return scene, yaw


@pytest.fixture(scope="module")
def frames() -> list[tuple[SyntheticScene, float, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    out = []
    for _ in range(12):
        scene, yaw = _random_scene(rng)
        bgr, depth_mm = render(scene, noise_std=2.0, rng=rng)
        out.append((scene, yaw, bgr, depth_to_metres(depth_mm, "16UC1")))
    return out


def _locate(loc: ObjectLocalizer, scene: SyntheticScene, bgr: np.ndarray, depth_m: np.ndarray):
    intr = CameraIntrinsics(scene.K)
    dets = loc.detect(bgr)
    T_bc = loc.calibration_sample(dets, depth_m, intr)
    return T_bc, loc.locate_object(dets, depth_m, intr, T_bc)


@pytest.mark.parametrize("api", ["detector", "legacy"])
def test_accuracy_on_random_poses(api: str, frames: list) -> None:
    pos_err, yaw_err, cam_err = [], [], []
    for scene, yaw, bgr, depth_m in frames:
        loc = _localizer(scene, aruco=LegacyArucoShim() if api == "legacy" else None)
        assert loc.detector.api == api
        T_bc, obj = _locate(loc, scene, bgr, depth_m)
        pos_err.append(1000 * np.linalg.norm(obj.position - scene.T_base_cube[:3, 3]))
        yaw_err.append(yaw_error_deg(obj.yaw, yaw))
        cam_err.append(1000 * np.linalg.norm(T_bc[:3, 3] - scene.T_base_camera[:3, 3]))
        assert rotation_angle(T_bc[:3, :3], scene.T_base_camera[:3, :3]) < np.radians(0.5)
    assert np.median(pos_err) <= 1.5 and max(pos_err) <= 3.0, pos_err
    assert np.median(yaw_err) <= 1.5 and max(yaw_err) <= 4.0, yaw_err
    assert max(cam_err) <= 2.0, cam_err


def test_depth_hole_at_marker_centre(frames: list) -> None:
    scene, _, bgr, depth_m = frames[0]
    loc = _localizer(scene)
    intr = CameraIntrinsics(scene.K)
    dets = loc.detect(bgr)
    T_bc = loc.calibration_sample(dets, depth_m, intr)
    ref = loc.locate_object(dets, depth_m, intr, T_bc).position
    holed = depth_m.copy()
    c = np.round(dets[scene.object_marker_id].centre).astype(int)
    r = int(dets[scene.object_marker_id].side_px * 0.3)
    cv2.circle(holed, (int(c[0]), int(c[1])), r, np.nan, -1)  # type: ignore[call-overload]
    holed[c[1] - 2 : c[1] + 3, :] = np.nan  # and a stripe through it
    obj = loc.locate_object(dets, holed, intr, T_bc)
    assert np.isnan(holed[c[1], c[0]])
    assert 1000 * np.linalg.norm(obj.position - ref) < 1.0
    assert 1000 * np.linalg.norm(obj.position - scene.T_base_cube[:3, 3]) < 3.0
    # speckle outliers (flying pixels) inside the marker are rejected by the plane fit
    speckle = depth_m.copy()
    ys, xs = np.nonzero(np.isfinite(speckle))
    pick = np.random.default_rng(0).choice(len(ys), len(ys) // 50, replace=False)
    speckle[ys[pick], xs[pick]] += 0.3
    assert 1000 * np.linalg.norm(loc.locate_object(dets, speckle, intr, T_bc).position - ref) < 1.0


def test_all_depth_invalid_at_marker(frames: list) -> None:
    scene, _, bgr, depth_m = frames[1]
    loc = _localizer(scene)
    intr = CameraIntrinsics(scene.K)
    dets = loc.detect(bgr)
    T_bc = loc.calibration_sample(dets, depth_m, intr)
    d = dets[scene.object_marker_id]
    blank = depth_m.copy()
    x0, y0 = np.floor(d.corners.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(d.corners.max(axis=0)).astype(int) + 2
    blank[y0:y1, x0:x1] = np.nan
    with pytest.raises(DepthUnavailableError):
        loc.locate_object(dets, blank, intr, T_bc)
    too_far = np.where(np.isfinite(depth_m), 9.0, np.nan).astype(np.float32)
    with pytest.raises(DepthUnavailableError):
        loc.locate_object(dets, too_far, intr, T_bc)


def test_missing_markers(frames: list) -> None:
    scene, _, bgr, depth_m = frames[2]
    loc = _localizer(scene)
    intr = CameraIntrinsics(scene.K)
    with pytest.raises(MarkerNotFoundError):
        loc.calibration_sample({}, depth_m, intr)
    with pytest.raises(MarkerNotFoundError):
        loc.locate_object({}, depth_m, intr, np.eye(4))


def test_centre_offset_convention(frames: list) -> None:
    """Offset h/2 along the inward marker normal gives the cube centre; 0 the top face."""
    scene, _, bgr, depth_m = frames[3]
    top = _localizer(scene)
    top.object_centre_offset_m = 0.0
    _, obj_top = _locate(top, scene, bgr, depth_m)
    _, obj_c = _locate(_localizer(scene), scene, bgr, depth_m)
    np.testing.assert_allclose(obj_top.position - obj_c.position, [0, 0, scene.cube_size / 2], atol=1.5e-3)
    top_centre = scene.T_base_cube[:3, 3] + [0, 0, scene.cube_size / 2]
    assert 1000 * np.linalg.norm(obj_top.position - top_centre) < 3.0


def test_tilted_cube_full_orientation() -> None:
    scene = SyntheticScene()
    R = rotation_about_z(0.4) @ quaternion_to_rotation([np.sin(0.1), 0.0, 0.0, np.cos(0.1)])  # 11.5 deg tilt
    scene.T_base_cube = make_transform(R, [0.5, 0.12, 0.05])  # floating: only the top face matters
    bgr, depth_mm = render(scene)
    loc = _localizer(scene, orientation="full")
    _, obj = _locate(loc, scene, bgr, depth_to_metres(depth_mm, "16UC1"))
    assert 1000 * np.linalg.norm(obj.position - scene.T_base_cube[:3, 3]) < 3.0
    assert np.degrees(rotation_angle(obj.T_base_object[:3, :3], R)) < 2.5
    loc_yaw = _localizer(scene, orientation="yaw_only")
    _, obj_y = _locate(loc_yaw, scene, bgr, depth_to_metres(depth_mm, "16UC1"))
    np.testing.assert_allclose(obj_y.T_base_object[:3, 2], [0, 0, 1], atol=1e-12)


def test_32fc1_depth_equivalent(frames: list) -> None:
    scene, _, bgr, depth_m = frames[4]
    depth_f = depth_to_metres(np.where(np.isnan(depth_m), 0.0, depth_m).astype(np.float32), "32FC1")
    _, a = _locate(_localizer(scene), scene, bgr, depth_m)
    _, b = _locate(_localizer(scene), scene, bgr, depth_f)
    np.testing.assert_allclose(a.position, b.position, atol=1e-6)


def test_pnp_uses_depth_normal_to_pick_ippe_solution(frames: list) -> None:
    scene, _, bgr, depth_m = frames[5]
    loc = _localizer(scene)
    intr = CameraIntrinsics(scene.K)
    det = loc.detect(bgr)[scene.calibration_marker_id]
    pose = estimate_marker_pose(det, scene.calibration_marker_size, depth_m, intr)
    T_cm_true = np.linalg.inv(scene.T_base_camera) @ scene.T_base_calibration_marker
    assert np.degrees(rotation_angle(pose.T_camera_marker[:3, :3], T_cm_true[:3, :3])) < 0.5
    assert 1000 * np.linalg.norm(pose.T_camera_marker[:3, 3] - T_cm_true[:3, 3]) < 1.5
    assert pose.n_depth_px > 500 and pose.depth_rms_m < 0.002


def test_deproject_inverts_projection_with_distortion() -> None:
    K = np.array([[600.0, 0, 320], [0, 605.0, 240], [0, 0, 1]])
    D = np.array([0.1, -0.05, 0.001, -0.002, 0.01])
    pts = np.array([[0.1, -0.05, 0.6], [-0.2, 0.1, 0.9], [0.0, 0.0, 0.5]])
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)
    back = deproject(uv.reshape(-1, 2), pts[:, 2], CameraIntrinsics(K, D))
    np.testing.assert_allclose(back, pts, atol=1e-6)
    back0 = deproject(np.array([[320.0, 240.0]]), 0.5, CameraIntrinsics(K))
    np.testing.assert_allclose(back0, [[0, 0, 0.5]])


def test_camera_pose_from_marker_and_align() -> None:
    T_bm = make_transform(rotation_about_z(0.3), [0.4, -0.1, 0.0])
    T_bc = make_transform(quaternion_to_rotation([1.0, 0.0, 0.0, 0.0]), [0.4, 0.0, 0.6])  # looking down
    T_cm = np.linalg.inv(T_bc) @ T_bm
    np.testing.assert_allclose(camera_pose_from_marker(T_bm, T_cm), T_bc, atol=1e-12)
    R = rotation_about_z(0.5)
    n = np.array([0.0, np.sin(0.1), np.cos(0.1)])
    A = align_z_axis(R, n)
    np.testing.assert_allclose(A[:, 2], n, atol=1e-12)
    assert rotation_angle(A, R) == pytest.approx(0.1)


def test_calibrator_average_reject_reset() -> None:
    rng = np.random.default_rng(0)
    truth = make_transform(rotation_about_z(0.2), [0.1, 0.2, 0.6])
    cal = CameraCalibrator(n_frames=5, max_spread_m=0.01)
    assert not cal.calibrated and cal.T_base_camera is None
    done = False
    for k in range(6):
        T = truth.copy()
        T[:3, 3] += rng.normal(scale=0.001, size=3)
        if k == 2:
            T[:3, 3] += 0.2  # one bad sample
        done = cal.add(T)
    assert done and cal.rejected == 1 and cal.T_base_camera is not None
    np.testing.assert_allclose(cal.T_base_camera[:3, 3], truth[:3, 3], atol=2e-3)
    held = cal.T_base_camera
    cal.add(np.eye(4))  # held: further samples ignored
    np.testing.assert_array_equal(cal.T_base_camera, held)
    cal.reset()
    assert not cal.calibrated and cal.n_samples == 0
    cal.set_fixed(truth)
    np.testing.assert_array_equal(cal.T_base_camera, truth)
    with pytest.raises(ValueError):
        CameraCalibrator(0)


def test_calibrator_recovers_from_bad_first_sample() -> None:
    cal = CameraCalibrator(n_frames=3, max_spread_m=0.01)
    cal.add(make_transform(np.eye(3), [5.0, 5.0, 5.0]))  # wrong first sample
    good = make_transform(np.eye(3), [0.1, 0.2, 0.6])
    for _ in range(12):
        if cal.add(good):
            break
    assert cal.calibrated
    np.testing.assert_allclose(cal.T_base_camera, good)  # type: ignore[arg-type]


def test_invalid_configuration() -> None:
    with pytest.raises(ValueError):
        ObjectLocalizer(orientation="sideways")
    with pytest.raises(ValueError):
        ObjectLocalizer(object_marker_size_m=0.0)
