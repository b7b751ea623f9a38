"""Camera extrinsics and object pose from ArUco markers + aligned depth (paper Sec. 4.3).

Pipeline for one colour/depth pair (depth aligned to the colour camera, same intrinsics):

1. detect markers (:class:`perception.aruco.ArucoMarkerDetector`, contour corner refinement);
2. per marker, back-project the valid depth pixels inside the (slightly shrunk) marker quad
   and fit a plane to them (outliers rejected); the marker centre in the camera frame is the
   intersection of the ray through the image of the centre with that plane. Depth holes only
   remove pixels from the fit; a marker needs ``min_valid_depth_px`` valid pixels;
3. marker orientation from ``solvePnP(SOLVEPNP_IPPE_SQUARE)`` on the refined corners, the
   IPPE solution chosen (and, by default, its tilt corrected) with the depth-plane normal.
   The in-plane angle, hence the yaw, comes from the corners; PnP's translation is not used
   (it is biased by several % in range for markers a few tens of pixels wide);
4. camera pose: ``T_base_camera = T_base_calib @ inv(T_camera_calib)`` for the fixed
   calibration marker of known base-frame pose, averaged over frames by
   :class:`CameraCalibrator`;
5. object: the marker is on the cube's *top* face, so the measured point is the top-face
   centre. The reported position is that point moved by ``object_centre_offset_m`` along
   the *inward* marker normal (``-z`` of the marker frame); with the default half cube size
   (0.02 m for the 4 cm cube) it is the cube centre, with 0 it is the top-face centre.

Marker frame (OpenCV ArUco convention): origin at the marker centre, x to the right and y
up in the printed marker, z out of the printed face. Corner order TL, TR, BR, BL.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

from klsac_common.geometry import (
    average_transforms,
    invert_transform,
    make_transform,
    rotation_about_z,
    yaw_of,
)
from perception.aruco import ArucoMarkerDetector, MarkerDetection
from perception.conversions import CameraIntrinsics
from perception.errors import DepthUnavailableError, MarkerNotFoundError, PerceptionError

__all__ = [
    "ORIENTATION_MODES",
    "CameraCalibrator",
    "DepthConfig",
    "MarkerPose",
    "ObjectLocalizer",
    "ObjectPose",
    "align_z_axis",
    "camera_pose_from_marker",
    "deproject",
    "estimate_marker_pose",
    "marker_object_points",
    "measure_marker_plane",
]

#: ``yaw_only``: orientation = rotation about base z by the marker yaw (object resting on a
#: horizontal table); ``full``: the marker's full 3-D orientation.
ORIENTATION_MODES = ("yaw_only", "full")


@dataclass(frozen=True)
class DepthConfig:
    """How the depth at a marker is measured.

    Attributes:
        shrink: the depth pixels used lie inside the marker quad scaled by this factor about
            its centre (keeps clear of edges where depth may mix with the background).
        min_valid_depth_px: fewer valid pixels than this -> :class:`DepthUnavailableError`.
        min_depth_m, max_depth_m: valid depth range (D435i: ~0.1 m to 10 m).
        outlier_threshold_m: plane-fit residual above which a pixel is dropped (after a first
            fit); also at least 3 robust standard deviations.
    """

    shrink: float = 0.8
    min_valid_depth_px: int = 12
    min_depth_m: float = 0.1
    max_depth_m: float = 5.0
    outlier_threshold_m: float = 0.004


def marker_object_points(size_m: float) -> np.ndarray:
    """3-D corners (TL, TR, BR, BL) of a ``size_m`` marker in its own frame, as IPPE_SQUARE
    requires."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]], dtype=np.float64)


def _normalised_rays(uv: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """(N, 2) pixels to (N, 3) rays with z = 1 (undistorted if ``D`` is non-zero)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if np.any(intr.D):
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), intr.K, intr.D).reshape(-1, 2)
    else:
        K = intr.K
        xy = np.empty_like(uv)
        xy[:, 1] = (uv[:, 1] - K[1, 2]) / K[1, 1]
        xy[:, 0] = (uv[:, 0] - K[0, 2] - K[0, 1] * xy[:, 1]) / K[0, 0]
    return np.column_stack([xy, np.ones(len(xy))])


def deproject(uv: np.ndarray, z: np.ndarray | float, intr: CameraIntrinsics) -> np.ndarray:
    """Pinhole back-projection: pixels ``(N, 2)`` with depth ``z`` (metres along the optical
    axis) to camera-frame points ``(N, 3)``: ``X = z K^-1 [u, v, 1]^T``."""
    rays = _normalised_rays(uv, intr)
    return rays * np.asarray(z, dtype=np.float64).reshape(-1, 1)


@dataclass(frozen=True)
class MarkerPose:
    """A marker measured in the camera (optical) frame."""

    marker_id: int
    T_camera_marker: np.ndarray  #: 4x4, origin at the marker centre (from depth)
    n_depth_px: int  #: valid depth pixels used
    depth_rms_m: float  #: plane-fit residual RMS
    reprojection_error_px: float  #: of the chosen IPPE solution
    detection: MarkerDetection


def measure_marker_plane(
    detection: MarkerDetection,
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    cfg: DepthConfig = DepthConfig(),
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Plane through the valid depth pixels inside the marker; its hit by the centre ray.

    Args:
        detection: the marker.
        depth_m: float depth in metres, NaN where invalid, aligned with the colour image.
        intr: colour (= aligned depth) intrinsics.
        cfg: sampling settings.

    Returns:
        ``(centre_xyz, normal, n_valid, rms)``: centre point in the camera frame, unit plane
        normal pointing towards the camera, number of pixels used and residual RMS (m).

    Raises:
        DepthUnavailableError: fewer than ``cfg.min_valid_depth_px`` valid pixels.
    """
    h, w = depth_m.shape[:2]
    c = detection.centre
    quad = c + cfg.shrink * (detection.corners - c)
    x0, y0 = np.floor(quad.min(axis=0)).astype(int)
    x1, y1 = np.ceil(quad.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 < x0 or y1 < y0:
        raise DepthUnavailableError(f"marker {detection.marker_id} is outside the depth image")
    mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), dtype=np.uint8)
    pts = np.round((quad - [x0, y0]) * 16).astype(np.int32)
    cv2.fillConvexPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=4)
    roi = depth_m[y0 : y1 + 1, x0 : x1 + 1]
    valid = (mask > 0) & np.isfinite(roi) & (roi >= cfg.min_depth_m) & (roi <= cfg.max_depth_m)
    vs, us = np.nonzero(valid)
    if us.size < cfg.min_valid_depth_px:
        raise DepthUnavailableError(
            f"marker {detection.marker_id}: {us.size} valid depth pixels < {cfg.min_valid_depth_px}"
        )
    z = roi[vs, us].astype(np.float64)
    uv = np.column_stack([us + x0, vs + y0]).astype(np.float64)
    P = deproject(uv, z, intr)
    # Initial inliers: within the marker's own metric extent of the median depth (a plane
    # through the marker cannot span more); drops flying pixels before the first fit.
    z_med = float(np.median(z))
    extent = float(np.linalg.norm(quad[0] - quad[2])) * z_med / float(intr.K[0, 0])
    keep = np.abs(z - z_med) <= max(extent, cfg.outlier_threshold_m)
    if keep.sum() < cfg.min_valid_depth_px:
        keep = np.ones(len(P), dtype=bool)
    centroid, normal = P.mean(axis=0), np.array([0.0, 0.0, -1.0])
    for _ in range(2):  # fit, drop outliers, refit
        Q = P[keep]
        centroid = Q.mean(axis=0)
        _, s, vt = np.linalg.svd(Q - centroid, full_matrices=False)
        normal = vt[-1]
        if s[1] < 1e-9:  # degenerate (collinear) support: assume fronto-parallel
            normal = np.array([0.0, 0.0, -1.0])
        res = np.abs((P - centroid) @ normal)
        mad = np.median(res[keep]) * 1.4826
        new_keep = res <= max(cfg.outlier_threshold_m, 3.0 * mad)
        if new_keep.sum() < cfg.min_valid_depth_px or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    if normal[2] > 0.0:  # towards the camera
        normal = -normal
    ray = _normalised_rays(c, intr)[0]
    denom = float(ray @ normal)
    if abs(denom) < 1e-6:  # plane seen edge-on: fall back to the median depth
        centre = ray * float(np.median(P[keep, 2]))
    else:
        centre = ray * float(centroid @ normal) / denom
    rms = float(np.sqrt(np.mean(((P[keep] - centroid) @ normal) ** 2)))
    return centre, normal, int(keep.sum()), rms


def align_z_axis(R: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Smallest rotation of frame ``R`` that turns its z axis onto ``normal``.

    Keeps the in-plane angle of ``R`` (used to put the depth-plane tilt under the PnP yaw).
    """
    z = R[:, 2]
    n = normal / np.linalg.norm(normal)
    v = np.cross(z, n)
    s, c = np.linalg.norm(v), float(z @ n)
    if s < 1e-12:
        return R.copy()
    k = v / s
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    angle = np.arctan2(s, c)
    A = np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * (Kx @ Kx)
    return A @ R


def estimate_marker_pose(
    detection: MarkerDetection,
    size_m: float,
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    cfg: DepthConfig = DepthConfig(),
    use_depth_normal: bool = True,
) -> MarkerPose:
    """Pose of a marker in the camera frame: rotation from IPPE_SQUARE PnP, position from depth.

    Of the (up to two) IPPE solutions the one whose z axis is closest to the depth-plane
    normal is taken; with ``use_depth_normal`` its z axis is then aligned to that normal
    (depth over hundreds of pixels measures tilt better than four corners do; yaw is kept).

    Raises:
        DepthUnavailableError: see :func:`measure_marker_plane`.
        PerceptionError: PnP failed.
    """
    centre, normal, n_valid, rms = measure_marker_plane(detection, depth_m, intr, cfg)
    img = detection.corners.reshape(4, 1, 2).astype(np.float64)
    ok, rvecs, _tvecs, errs = cv2.solvePnPGeneric(
        marker_object_points(size_m), img, intr.K, intr.D, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if not ok or len(rvecs) == 0:
        raise PerceptionError(f"solvePnP failed for marker {detection.marker_id}")
    best: tuple[float, np.ndarray, float] | None = None
    for k, rvec in enumerate(rvecs):
        R, _ = cv2.Rodrigues(rvec)
        score = float(R[:, 2] @ normal)
        err = float(np.asarray(errs).reshape(-1)[k]) if errs is not None else float("nan")
        if best is None or score > best[0]:
            best = (score, R, err)
    assert best is not None
    _, R, err = best
    if use_depth_normal:
        R = align_z_axis(R, normal)
    return MarkerPose(detection.marker_id, make_transform(R, centre), n_valid, rms, err, detection)


def camera_pose_from_marker(T_base_marker: np.ndarray, T_camera_marker: np.ndarray) -> np.ndarray:
    """``T_base_camera = T_base_marker @ inv(T_camera_marker)``."""
    return T_base_marker @ invert_transform(T_camera_marker)


class CameraCalibrator:
    """Averages per-frame camera poses over the first ``n_frames``, then holds the result.

    Args:
        n_frames: samples to average (>= 1).
        max_spread_m: samples farther than this from the running median translation are
            rejected (a bad detection must not pull the average).
    """

    def __init__(self, n_frames: int = 10, max_spread_m: float = 0.01) -> None:
        if n_frames < 1:
            raise ValueError("n_frames must be >= 1")
        self.n_frames = n_frames
        self.max_spread_m = max_spread_m
        self._samples: list[np.ndarray] = []
        self._result: np.ndarray | None = None
        self.rejected = 0

    @property
    def calibrated(self) -> bool:
        return self._result is not None

    @property
    def n_samples(self) -> int:
        return len(self._samples)

    @property
    def T_base_camera(self) -> np.ndarray | None:
        """The held average, or None before ``n_frames`` samples were collected."""
        return None if self._result is None else self._result.copy()

    def reset(self) -> None:
        """Discard samples and result (re-calibration)."""
        self._samples.clear()
        self._result = None
        self.rejected = 0

    def set_fixed(self, T_base_camera: np.ndarray) -> None:
        """Hold a given extrinsic (fixed-calibration mode)."""
        self._samples.clear()
        self._result = np.array(T_base_camera, dtype=np.float64)

    def add(self, T_base_camera: np.ndarray) -> bool:
        """Add one sample; returns True once calibrated (further samples are ignored)."""
        if self._result is not None:
            return True
        if self._samples:
            med = np.median([T[:3, 3] for T in self._samples], axis=0)
            if np.linalg.norm(T_base_camera[:3, 3] - med) > self.max_spread_m:
                self.rejected += 1
                if self.rejected > 2 * self.n_frames:  # the first samples were the bad ones
                    self.reset()
                return False
        self._samples.append(np.array(T_base_camera, dtype=np.float64))
        if len(self._samples) >= self.n_frames:
            self._result = average_transforms(self._samples)
        return self._result is not None


@dataclass(frozen=True)
class ObjectPose:
    """The object in the robot base frame."""

    T_base_object: np.ndarray  #: 4x4; orientation per ``orientation`` mode
    position: np.ndarray  #: (3,) object reference point (cube centre by default), metres
    yaw: float  #: heading of the marker x axis about base z, radians
    marker: MarkerPose  #: the object marker in the camera frame


@dataclass
class ObjectLocalizer:
    """Marker detection + localisation with one configuration (library entry point).

    Attributes:
        object_marker_id, object_marker_size_m: the marker on the cube's top face
            (``size`` is the black square's side).
        object_centre_offset_m: reported point = measured marker centre moved this far along
            the inward marker normal (cube centre: half the cube size; top face: 0).
        calibration_marker_id, calibration_marker_size_m, T_base_calibration_marker: the fixed
            calibration marker and its pose in the base frame.
        dictionary, corner_refinement: ArUco settings.
        orientation: one of :data:`ORIENTATION_MODES`.
        use_depth_normal: correct the PnP tilt with the depth-plane normal.
        depth: :class:`DepthConfig`.
        aruco: alternative ``cv2.aruco``-like module (legacy-API shim in tests).
    """

    object_marker_id: int = 1
    object_marker_size_m: float = 0.032
    object_centre_offset_m: float = 0.02
    calibration_marker_id: int = 0
    calibration_marker_size_m: float = 0.08
    T_base_calibration_marker: np.ndarray = field(default_factory=lambda: np.eye(4))
    dictionary: str = "DICT_4X4_50"
    corner_refinement: str = "contour"
    orientation: str = "yaw_only"
    use_depth_normal: bool = True
    depth: DepthConfig = field(default_factory=DepthConfig)
    aruco: object | None = None

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATION_MODES:
            raise ValueError(f"orientation must be one of {ORIENTATION_MODES}")
        if self.object_marker_size_m <= 0 or self.calibration_marker_size_m <= 0:
            raise ValueError("marker sizes must be positive")
        self.detector = ArucoMarkerDetector(self.dictionary, self.corner_refinement, self.aruco)

    def detect(self, image: np.ndarray) -> dict[int, MarkerDetection]:
        """Markers in a BGR or grey image, by id."""
        return self.detector.detect(image)

    def _marker(
        self,
        detections: Mapping[int, MarkerDetection],
        marker_id: int,
        size_m: float,
        depth_m: np.ndarray,
        intr: CameraIntrinsics,
    ) -> MarkerPose:
        det = detections.get(marker_id)
        if det is None:
            raise MarkerNotFoundError(f"marker {marker_id} not detected")
        return estimate_marker_pose(det, size_m, depth_m, intr, self.depth, self.use_depth_normal)

    def calibration_sample(
        self, detections: Mapping[int, MarkerDetection], depth_m: np.ndarray, intr: CameraIntrinsics
    ) -> np.ndarray:
        """One ``T_base_camera`` estimate from the calibration marker.

        Raises:
            MarkerNotFoundError, DepthUnavailableError, PerceptionError.
        """
        pose = self._marker(
            detections, self.calibration_marker_id, self.calibration_marker_size_m, depth_m, intr
        )
        return camera_pose_from_marker(self.T_base_calibration_marker, pose.T_camera_marker)

    def locate_object(
        self,
        detections: Mapping[int, MarkerDetection],
        depth_m: np.ndarray,
        intr: CameraIntrinsics,
        T_base_camera: np.ndarray,
    ) -> ObjectPose:
        """The object's pose in the base frame.

        Raises:
            MarkerNotFoundError, DepthUnavailableError, PerceptionError.
        """
        m = self._marker(detections, self.object_marker_id, self.object_marker_size_m, depth_m, intr)
        T_cm = m.T_camera_marker
        p_cam = T_cm[:3, 3] - self.object_centre_offset_m * T_cm[:3, 2]
        R_base = T_base_camera[:3, :3] @ T_cm[:3, :3]
        p_base = T_base_camera[:3, :3] @ p_cam + T_base_camera[:3, 3]
        yaw = yaw_of(R_base)
        R_out = rotation_about_z(yaw) if self.orientation == "yaw_only" else R_base
        return ObjectPose(make_transform(R_out, p_base), p_base, yaw, m)
