"""Simulated D435i: image format, intrinsics vs the rendered projection, depth, ArUco."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ur5_sim_bridge.envs import EnvConfig, UR5GraspEnv
from ur5_sim_bridge.envs.camera import (
    depth_buffer_to_metres,
    depth_buffer_to_mm,
    intrinsics,
    look_at,
    project,
)


def detector(cfg: EnvConfig) -> cv2.aruco.ArucoDetector:
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.aruco_dictionary))
    return cv2.aruco.ArucoDetector(aruco, cv2.aruco.DetectorParameters())


def detect(cfg: EnvConfig, rgb: np.ndarray) -> dict[int, np.ndarray]:
    corners, ids, _ = detector(cfg).detectMarkers(rgb)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}


def marker_corners(pose: np.ndarray, size: float) -> np.ndarray:
    """3D corners in OpenCV order (top-left, top-right, bottom-right, bottom-left)."""
    s = size / 2
    local = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]])
    return local @ pose[:3, :3].T + pose[:3, 3]


def test_frame_format(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=0)
    f = grasp_env.render_rgbd()
    assert (f.width, f.height) == (640, 480)
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth_mm.shape == (480, 640) and f.depth_mm.dtype == np.uint16
    assert f.K.shape == (3, 3) and f.K.dtype == np.float64
    np.testing.assert_allclose(f.K, grasp_env.camera_intrinsics())
    assert f.K[0, 0] == pytest.approx(617.2, abs=0.5)  # D435i colour at 640x480
    t = f.T_base_camera
    np.testing.assert_allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t, grasp_env.camera_pose())
    # Optical frame: z towards the look-at point, y (image down) has a negative z component.
    cfg = grasp_env.cfg
    view = np.subtract(cfg.camera_target, cfg.camera_eye)
    np.testing.assert_allclose(t[:3, 2], view / np.linalg.norm(view), atol=1e-12)
    assert t[2, 1] < 0
    small = grasp_env.render_rgbd(320, 240)
    assert small.rgb.shape == (240, 320, 3) and small.K[0, 0] == pytest.approx(f.K[0, 0] / 2)


def test_render_mode_rgb_array() -> None:
    env = UR5GraspEnv(EnvConfig(camera_width=80, camera_height=60), render_mode="rgb_array")
    try:
        env.reset(seed=0)
        img = env.render()
        assert img is not None and img.shape == (60, 80, 3)
    finally:
        env.close()


@pytest.mark.parametrize("size", [(640, 480), (161, 121)])
def test_principal_point_matches_rendering(size: tuple[int, int]) -> None:
    """A top-down view of the calibration marker: the black square's pixel extent is
    centred on the projection of the marker centre (to within the half-pixel grid)."""
    m = EnvConfig().calibration_marker_position
    cfg = EnvConfig(camera_eye=(m[0] + 0.013, m[1] + 0.007, 0.5),
                    camera_target=(m[0] + 0.013, m[1] + 0.007, 0.0), camera_up=(1.0, 0.0, 0.0))
    env = UR5GraspEnv(cfg)
    try:
        env.reset(seed=0)
        f = env.render_rgbd(*size)
        gray = cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY)
        pose = env.calibration_marker_pose()
        u, v = project(pose[:3, 3][None], f.K, f.T_base_camera)[0]
        s = cfg.calibration_marker_size / 2
        edges = project(pose[:3, 3] + np.array([[0, s, 0], [0, -s, 0], [s, 0, 0], [-s, 0, 0]]), f.K, f.T_base_camera)
        # Pixels whose centre lies inside the marker's black border (image x = -base y here).
        row = np.where(gray[int(round(v))] < 60)[0]
        col = np.where(gray[:, int(round(u))] < 60)[0]
        expect_u = np.arange(np.ceil(edges[:2, 0].min()), np.floor(edges[:2, 0].max()) + 1)
        expect_v = np.arange(np.ceil(edges[2:, 1].min()), np.floor(edges[2:, 1].max()) + 1)
        assert abs(row.min() - expect_u.min()) <= 1 and abs(row.max() - expect_u.max()) <= 1
        assert abs(col.min() - expect_v.min()) <= 1 and abs(col.max() - expect_v.max()) <= 1
        assert abs((row.min() + row.max()) / 2 - u) <= 0.5
        assert abs((col.min() + col.max()) / 2 - v) <= 0.5
        det = detect(cfg, f.rgb)[cfg.calibration_marker_id]
        proj = project(marker_corners(pose, cfg.calibration_marker_size), f.K, f.T_base_camera)
        np.testing.assert_allclose(det.mean(axis=0), proj.mean(axis=0), atol=0.5)
    finally:
        env.close()


def test_aruco_markers_detected_over_object_region(grasp_env: UR5GraspEnv) -> None:
    cfg = grasp_env.cfg
    (x0, x1), (y0, y1) = cfg.object_region
    for x in (x0, x1):
        for y in (y0, y1):
            grasp_env.reset(seed=0, options={"object": [x, y], "target": [x0 + x1 - x, y0 + y1 - y]})
            f = grasp_env.render_rgbd()
            found = detect(cfg, f.rgb)
            assert set(found) == {cfg.object_marker_id, cfg.calibration_marker_id}
            for marker_id, pose, size in (
                (cfg.object_marker_id, grasp_env.object_marker_pose(), cfg.object_marker_size),
                (cfg.calibration_marker_id, grasp_env.calibration_marker_pose(), cfg.calibration_marker_size),
            ):
                proj = project(marker_corners(pose, size), f.K, f.T_base_camera)
                # Same corner order (not mirrored/rotated) and within the detector's accuracy.
                assert np.max(np.abs(found[marker_id] - proj)) < 2.0


def test_depth_is_optical_z_in_mm(grasp_env: UR5GraspEnv) -> None:
    grasp_env.reset(seed=0, options={"object": [0.47, 0.11], "target": [0.40, -0.02]})
    f = grasp_env.render_rgbd()
    top = grasp_env.object_marker_pose()[:3, 3]
    u, v = project(top[None], f.K, f.T_base_camera)[0]
    z = (np.linalg.inv(f.T_base_camera) @ np.append(top, 1.0))[2]
    assert f.depth_mm[int(round(v)), int(round(u))] == pytest.approx(z * 1000, abs=2)
    # A table pixel: back-project it with K and the depth -> a point on the table plane.
    r, c = 400, 100
    d = f.depth_mm[r, c] * 1e-3
    ray = np.linalg.inv(f.K) @ np.array([c, r, 1.0])
    p = f.T_base_camera[:3, :3] @ (ray * d) + f.T_base_camera[:3, 3]
    assert p[2] == pytest.approx(grasp_env.cfg.table_top_z, abs=3e-3)


def test_depth_conversion_by_hand() -> None:
    near, far = 0.1, 4.0
    assert depth_buffer_to_metres(0.0, near, far) == pytest.approx(near)
    assert depth_buffer_to_metres(1.0 - 1e-9, near, far) == pytest.approx(far, rel=1e-3)
    d = (1 / near - 1 / 0.5) / (1 / near - 1 / far)  # OpenGL buffer value of z = 0.5 m
    assert depth_buffer_to_metres(d, near, far) == pytest.approx(0.5)
    mm = depth_buffer_to_mm(np.array([[d, 1.0]]), near, far)
    assert mm.dtype == np.uint16 and mm.tolist() == [[500, 0]]  # 0 = no return


def test_look_at_and_intrinsics_by_hand() -> None:
    t = look_at([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # looking along -x, z up
    np.testing.assert_allclose(t[:3, 2], [-1, 0, 0])
    np.testing.assert_allclose(t[:3, 0], [0, 1, 0], atol=1e-12)  # image right = +y
    np.testing.assert_allclose(t[:3, 1], [0, 0, -1], atol=1e-12)  # image down = -z
    k = intrinsics(640, 480, 90.0)
    assert k[1, 1] == pytest.approx(240.0) and k[0, 0] == pytest.approx(240.0)


def test_calibration_marker_gives_camera_pose(grasp_env: UR5GraspEnv) -> None:
    """Section 4.3: the camera pose from the fixed ArUco marker (solvePnP) is close to the
    ground truth (PnP range is biased by a few mm at this marker size)."""
    cfg = grasp_env.cfg
    grasp_env.reset(seed=0)
    f = grasp_env.render_rgbd()
    corners = detect(cfg, f.rgb)[cfg.calibration_marker_id]
    s = cfg.calibration_marker_size / 2
    obj = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, corners.astype(np.float64), f.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert ok
    t_cam_marker = np.eye(4)
    t_cam_marker[:3, :3] = cv2.Rodrigues(rvec)[0]
    t_cam_marker[:3, 3] = tvec.ravel()
    t_base_cam = grasp_env.calibration_marker_pose() @ np.linalg.inv(t_cam_marker)
    assert np.linalg.norm(t_base_cam[:3, 3] - f.T_base_camera[:3, 3]) < 0.02
    r_err = t_base_cam[:3, :3].T @ f.T_base_camera[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(r_err) - 1) / 2, -1, 1))) < 1.0


def test_calibration_marker_pose_is_configurable() -> None:
    cfg = EnvConfig(calibration_marker_id=7, calibration_marker_size=0.06,
                    calibration_marker_position=(0.66, 0.2, 0.001), calibration_marker_yaw=0.5)
    env = UR5GraspEnv(cfg)
    try:
        env.reset(seed=0)
        pose = env.calibration_marker_pose()
        np.testing.assert_allclose(pose[:3, 3], cfg.calibration_marker_position)
        np.testing.assert_allclose(pose[:2, 0], [np.cos(0.5), np.sin(0.5)])
        f = env.render_rgbd()
        found = detect(cfg, f.rgb)
        assert 7 in found
        proj = project(marker_corners(pose, cfg.calibration_marker_size), f.K, f.T_base_camera)
        assert np.max(np.abs(found[7] - proj)) < 2.0
    finally:
        env.close()
