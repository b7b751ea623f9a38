"""Accuracy on frames rendered by the simulated D435i (pybullet, 640x480) over 36 cube poses.

The cube is placed with a random position in the task's object region and a random yaw
(set on the pybullet body: ``reset()`` places it axis-aligned). The camera is calibrated once
from the calibration marker (averaged over the first frames) and held, as the node does.
Goals (issue): median position error <= 2 mm, max <= 5 mm, median yaw error <= 2 deg; the
detection rate is reported.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from perception_testutils import LegacyArucoShim, add_sim_path, yaw_error_deg

from perception.conversions import CameraIntrinsics, depth_to_metres, to_bgr
from perception.errors import PerceptionError
from perception.localization import CameraCalibrator, ObjectLocalizer

add_sim_path()
envs = pytest.importorskip("ur5_sim_bridge.envs", reason="simulator not available")

N_POSES = 36


@pytest.fixture(scope="module")
def sim() -> Any:
    env = envs.UR5GraspEnv()
    env.reset(seed=0)
    yield env.unwrapped
    env.close()


@pytest.fixture(scope="module")
def rendered(sim: Any) -> list[tuple[Any, np.ndarray, float]]:
    """(frame, true cube centre, true yaw) for N_POSES random poses."""
    rng = np.random.default_rng(2023)
    cfg, sc = sim.cfg, sim._scene
    out = []
    for _ in range(N_POSES):
        (x0, x1), (y0, y1) = cfg.object_region
        x, y, yaw = rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)
        sc.client.resetBasePositionAndOrientation(
            sc.cube, [x, y, cfg.target_z], sc.client.getQuaternionFromEuler([0.0, 0.0, yaw])
        )
        frame = sim.render_rgbd()
        pos, _ = sim.object_pose()
        out.append((frame, pos, float(yaw)))
    return out


def _localizer(sim: Any, **kw: Any) -> ObjectLocalizer:
    cfg = sim.cfg
    return ObjectLocalizer(
        object_marker_id=cfg.object_marker_id,
        object_marker_size_m=cfg.object_marker_size,
        object_centre_offset_m=cfg.object_size / 2,
        calibration_marker_id=cfg.calibration_marker_id,
        calibration_marker_size_m=cfg.calibration_marker_size,
        T_base_calibration_marker=sim.calibration_marker_pose(),
        dictionary=cfg.aruco_dictionary,
        **kw,
    )


@pytest.mark.parametrize("api", ["detector", "legacy"])
def test_sim_render_accuracy(sim: Any, rendered: list, api: str) -> None:
    loc = _localizer(sim, aruco=LegacyArucoShim() if api == "legacy" else None)
    cal = CameraCalibrator(n_frames=5)
    pos_err, yaw_err, misses = [], [], 0
    for frame, true_pos, true_yaw in rendered:
        bgr = to_bgr(frame.rgb, "rgb8")
        depth_m = depth_to_metres(frame.depth_mm, "16UC1")
        intr = CameraIntrinsics(frame.K)
        dets = loc.detect(bgr)
        if not cal.calibrated:
            cal.add(loc.calibration_sample(dets, depth_m, intr))
        T_bc = cal.T_base_camera
        if T_bc is None:
            continue
        try:
            obj = loc.locate_object(dets, depth_m, intr, T_bc)
        except PerceptionError:
            misses += 1
            continue
        pos_err.append(1000 * float(np.linalg.norm(obj.position - true_pos)))
        yaw_err.append(yaw_error_deg(obj.yaw, true_yaw))
    evaluated = N_POSES - cal.n_frames + 1
    rate = len(pos_err) / evaluated
    print(f"[{api}] {evaluated} frames: detection rate {rate:.3f}, position median "
          f"{np.median(pos_err):.2f} mm max {max(pos_err):.2f} mm, yaw median "
          f"{np.median(yaw_err):.2f} deg max {max(yaw_err):.2f} deg")
    assert evaluated >= 30
    assert rate >= 0.95
    assert np.median(pos_err) <= 2.0 and max(pos_err) <= 5.0, pos_err
    assert np.median(yaw_err) <= 2.0, yaw_err
    T_true = rendered[0][0].T_base_camera
    assert T_bc is not None and 1000 * np.linalg.norm(T_bc[:3, 3] - T_true[:3, 3]) <= 5.0


def test_ground_truth_conventions(sim: Any, rendered: list) -> None:
    """Sim's object_marker_pose = cube centre + half the cube along the marker normal."""
    T_m = sim.object_marker_pose()
    pos, _ = sim.object_pose()
    np.testing.assert_allclose(T_m[:3, 3] - T_m[:3, 2] * sim.cfg.object_size / 2, pos, atol=1e-9)
    frame = rendered[0][0]
    assert frame.rgb.shape == (480, 640, 3) and frame.depth_mm.dtype == np.uint16


def test_camera_pose_error_is_what_the_localiser_sees(sim: Any) -> None:
    """Issue 17: ``randomization.camera_pose_error`` renders from the moved camera; the
    localiser on those frames, on the believed extrinsic, reports the cube where the
    in-process observation puts it in closed form (``believed * true^-1``), not where it is."""
    from ur5_sim_bridge.envs.randomization import (
        RandomizationConfig,
        RandomizedEnv,
        observed_through_camera_error,
    )

    env = RandomizedEnv(envs.UR5GraspEnv(), RandomizationConfig(camera_pose_error=(0.01, 0.02)))
    loc = _localizer(sim)
    believed = env.base.camera_pose()
    to_obs, to_true, seen = [], [], 0
    try:
        for seed in range(12):
            obs, info = env.reset(seed=5000 + seed)
            delta = info["randomization"]["camera_delta"]
            true_pos, _ = env.base.object_pose()
            expected = observed_through_camera_error(true_pos, believed, delta)
            np.testing.assert_allclose(obs[9:12], expected, atol=1e-6)  # the 15-D state's cube b
            frame = env.base.render_rgbd()
            assert not np.allclose(frame.T_base_camera, believed)  # rendered from the moved camera
            intr = CameraIntrinsics(frame.K)
            try:
                got = loc.locate_object(loc.detect(to_bgr(frame.rgb, "rgb8")), depth_to_metres(frame.depth_mm, "16UC1"),
                                        intr, believed).position
            except PerceptionError:
                continue
            seen += 1
            to_obs.append(1000 * float(np.linalg.norm(got - expected)))
            to_true.append(1000 * float(np.linalg.norm(got - true_pos)))
    finally:
        env.close()
    print(f"camera pose error: perceived - observed median {np.median(to_obs):.2f} mm, perceived - true median "
          f"{np.median(to_true):.2f} mm ({seen} frames)")
    assert seen >= 10
    assert np.median(to_obs) <= 1.5, to_obs  # the perception's own accuracy
    assert np.median(to_true) >= 6.0, to_true  # the camera error moved it


def test_the_gripper_marker_gives_the_gripper_centre() -> None:
    """``EnvConfig.observe_camera_gripper``: the scene renders the gripper's marker at its mount
    on the flange, and the marker's localised pose plus ``kinematics.gripper_centre_in_marker``
    is the gripper centre (reference: the DH forward kinematics of the simulated joints; the
    camera on its true extrinsic). Along the scripted expert's approach the marker is found in
    most frames and within 2 mm, and ``task.marker_visible`` (the in-process model of when it
    is found) calls every frame it is found in visible and agrees on >= 85 % of all; the
    default scene has no such marker."""
    import dataclasses

    from ur5_sim_bridge.envs.kinematics import (
        fk_flange,
        gripper_centre,
        gripper_centre_in_marker,
        rpy_transform,
    )
    from ur5_sim_bridge.envs.task import marker_visible

    base = envs.EnvConfig()
    cfg = dataclasses.replace(base, action_reference="setpoint", observe_setpoint=True,
                              observe_measured_gripper=True, observe_camera_gripper=True)
    loc = ObjectLocalizer(object_marker_id=cfg.gripper_marker_id, object_marker_size_m=cfg.gripper_marker_size,
                          object_centre_offset_m=0.0, orientation="full", dictionary=cfg.aruco_dictionary)
    offset = gripper_centre_in_marker(cfg.gripper_marker_mount)
    env = envs.UR5GraspEnv(cfg)
    errors, frames, agree = [], 0, 0
    try:
        for seed in (0, 1):
            obs, info = env.reset(seed=seed)
            expert = envs.ScriptedExpert(cfg)
            for _ in range(10):  # the approach, until the grasp
                frame = env.unwrapped.render_rgbd()
                intr = CameraIntrinsics(K=np.asarray(frame.K, dtype=np.float64), width=frame.width, height=frame.height)
                frames += 1
                sim = env.unwrapped
                T = fk_flange(sim.joint_positions()) @ rpy_transform(cfg.gripper_marker_mount)
                predicted = marker_visible(T, sim.camera_pose(), sim.camera_intrinsics(), cfg.camera_width,
                                           cfg.camera_height, cfg.gripper_marker_size)
                detections = loc.detect(to_bgr(frame.rgb, "rgb8"))
                found = cfg.gripper_marker_id in detections
                assert predicted or not found
                agree += int(predicted == found)
                try:
                    pose = loc.locate_object(detections, depth_to_metres(frame.depth_mm, "16UC1"),
                                             intr, frame.T_base_camera)
                except PerceptionError:
                    pass
                else:
                    g = pose.T_base_object[:3, :3] @ offset + pose.position
                    errors.append(float(np.linalg.norm(g - gripper_centre(env.unwrapped.joint_positions()))))
                obs, *_ = env.step(expert.act(obs, info))
    finally:
        env.close()
    assert len(errors) >= 0.6 * frames, f"gripper marker found in {len(errors)} of {frames} frames"
    assert np.median(errors) < 0.001 and max(errors) < 0.002, errors
    assert agree >= 0.85 * frames, f"marker_visible agrees on {agree} of {frames} frames"
    plain = envs.UR5GraspEnv(base)
    try:
        plain.reset(seed=0)
        frame = plain.unwrapped.render_rgbd()
        assert cfg.gripper_marker_id not in loc.detect(to_bgr(frame.rgb, "rgb8"))
    finally:
        plain.close()
