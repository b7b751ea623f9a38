"""Synthetic RGB-D frames with exact ground truth (tests and benchmarks; no simulator needed).

A pinhole camera looks at a horizontal table (``z = table_z`` in the base frame) carrying a
flat calibration marker on a white sheet and a cube whose top face shows the object marker
(centred, white margin). Colour is rendered at ``supersample`` x resolution (marker textures
warped with the exact homography of each face) and area-averaged down, which anti-aliases
edges like a real sensor; depth is ray-cast per pixel centre exactly (z along the optical
axis, millimetres, 0 = no return). Pixel centres are at integer coordinates (OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from klsac_common.geometry import make_transform, rotation_about_z
from perception.aruco import resolve_dictionary_id

__all__ = [
    "SyntheticScene",
    "default_intrinsics",
    "look_at",
    "render",
]


def default_intrinsics(width: int = 640, height: int = 480, vfov_deg: float = 42.5) -> np.ndarray:
    """D435i-like colour intrinsics (42.5 deg vertical FOV; 640x480 -> fx = fy ~ 617)."""
    fx = (height / 2.0) / np.tan(np.radians(vfov_deg) / 2.0)
    return np.array([[fx, 0.0, width / 2.0 - 0.5], [0.0, fx, height / 2.0 - 0.5], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """``T_base_camera`` of an optical frame (z forward, x right, y down) at ``eye`` looking at
    ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


@dataclass
class SyntheticScene:
    """Scene description; all poses in the base frame, metres.

    Defaults mirror the simulated workcell (``config/ur5_env.yaml``): camera at
    (0.86, 0.11, 0.55) looking at (0.52, 0.11, 0), calibration marker 0 (8 cm) at
    (0.68, 0.11), object marker 1 (32 mm) on a 4 cm cube.

    ``T_base_cube`` is the cube *centre* (the cube rests on the table when its z is
    ``table_z + cube_size/2``). The object marker frame is the cube frame translated to the
    top face, so the marker yaw equals the cube yaw.
    """

    K: np.ndarray = field(default_factory=default_intrinsics)
    width: int = 640
    height: int = 480
    T_base_camera: np.ndarray = field(
        default_factory=lambda: look_at(np.array([0.86, 0.11, 0.55]), np.array([0.52, 0.11, 0.0]))
    )
    dictionary: str = "DICT_4X4_50"
    table_z: float = 0.0
    cube_size: float = 0.04
    object_marker_id: int = 1
    object_marker_size: float = 0.032
    T_base_cube: np.ndarray = field(
        default_factory=lambda: make_transform(np.eye(3), [0.47, 0.11, 0.02])
    )
    calibration_marker_id: int = 0
    calibration_marker_size: float = 0.08
    T_base_calibration_marker: np.ndarray = field(
        default_factory=lambda: make_transform(np.eye(3), [0.68, 0.11, 0.0])
    )
    table_grey: int = 110
    cube_colour_bgr: tuple[int, int, int] = (40, 60, 200)

    @staticmethod
    def cube_pose(x: float, y: float, yaw: float, size: float = 0.04, table_z: float = 0.0) -> np.ndarray:
        """Pose of a cube resting on the table."""
        return make_transform(rotation_about_z(yaw), [x, y, table_z + size / 2.0])


def _marker_texture(dictionary: str, marker_id: int, marker_size: float, face_size: float) -> np.ndarray:
    aruco = cv2.aruco
    d = aruco.getPredefinedDictionary(resolve_dictionary_id(aruco, dictionary))
    cells = d.markerSize + 2
    side = cells * 60
    marker = aruco.generateImageMarker(d, marker_id, side, borderBits=1)
    face_px = int(round(side * face_size / marker_size))
    tex = np.full((face_px, face_px), 255, np.uint8)
    o = (face_px - side) // 2
    tex[o : o + side, o : o + side] = marker
    return cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR)


def _project(K: np.ndarray, T_camera_base: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pc = (T_camera_base[:3, :3] @ pts.T).T + T_camera_base[:3, 3]
    uvw = (K @ pc.T).T
    return uvw[:, :2] / uvw[:, 2:3]


def _warp_face(canvas: np.ndarray, tex: np.ndarray, quad: np.ndarray) -> None:
    """Paint ``tex`` onto the image quad (TL, TR, BR, BL) of ``canvas`` in place."""
    h, w = canvas.shape[:2]
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int) - 1, 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + 1, [w - 1, h - 1])
    if x1 <= x0 or y1 <= y0:
        return
    n = tex.shape[0]
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
    H = cv2.getPerspectiveTransform(src, (quad - [x0, y0]).astype(np.float32))
    roi = canvas[y0 : y1 + 1, x0 : x1 + 1]
    cv2.warpPerspective(
        tex, H, (roi.shape[1], roi.shape[0]), dst=roi, flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_TRANSPARENT,
    )


_CUBE_FACES = (  # corner indices (of the +-1 cube below) for the 5 faces other than the top
    ((0, 1, 2, 3), (0.0, 0.0, -1.0)),
    ((0, 1, 5, 4), (0.0, -1.0, 0.0)),
    ((1, 2, 6, 5), (1.0, 0.0, 0.0)),
    ((2, 3, 7, 6), (0.0, 1.0, 0.0)),
    ((3, 0, 4, 7), (-1.0, 0.0, 0.0)),
)
_CUBE_CORNERS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)


def _render_depth(scene: SyntheticScene) -> np.ndarray:
    """Exact z-depth (metres, inf = no hit) at every pixel centre."""
    K, T = scene.K, scene.T_base_camera
    u, v = np.meshgrid(np.arange(scene.width, dtype=np.float64), np.arange(scene.height, dtype=np.float64))
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    rays_c = np.stack([x, y, np.ones_like(x)], axis=-1).reshape(-1, 3)  # z_cam = 1 -> t = depth
    d = rays_c @ T[:3, :3].T
    o = T[:3, 3]
    depth = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = (scene.table_z - o[2]) / d[:, 2]
    depth = np.where(t_table > 0, t_table, depth)
    # cube: slab test in the cube frame
    Tc = scene.T_base_cube
    oc = Tc[:3, :3].T @ (o - Tc[:3, 3])
    dc = d @ Tc[:3, :3]
    h = scene.cube_size / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - oc) / dc
        t2 = (h - oc) / dc
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_near <= t_far) & (t_near > 0)
    depth = np.where(hit & (t_near < depth), t_near, depth)
    return depth.reshape(scene.height, scene.width)


def render(
    scene: SyntheticScene,
    supersample: int = 4,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render ``(bgr uint8 HxWx3, depth_mm uint16 HxW)``.

    Args:
        scene: what to draw.
        supersample: colour supersampling factor (1 = none).
        noise_std: Gaussian colour noise (grey levels).
        rng: generator for the noise.
    """
    S = int(supersample)
    K_hi = scene.K.copy()
    K_hi[:2, :] *= S
    K_hi[0, 2] = S * (scene.K[0, 2] + 0.5) - 0.5
    K_hi[1, 2] = S * (scene.K[1, 2] + 0.5) - 0.5
    T_cb = np.linalg.inv(scene.T_base_camera)
    canvas = np.full((scene.height * S, scene.width * S, 3), scene.table_grey, np.uint8)

    # calibration sheet (white margin of a quarter marker size) on the table
    cm = scene.calibration_marker_size
    sheet = cm * 1.5
    tex = _marker_texture(scene.dictionary, scene.calibration_marker_id, cm, sheet)
    hs = sheet / 2.0
    quad3 = np.array([[-hs, hs, 0], [hs, hs, 0], [hs, -hs, 0], [-hs, -hs, 0]], np.float64)
    Tm = scene.T_base_calibration_marker
    _warp_face(canvas, tex, _project(K_hi, T_cb, (Tm[:3, :3] @ quad3.T).T + Tm[:3, 3]))

    # cube: visible side faces flat-shaded, then the textured top face
    Tc = scene.T_base_cube
    h = scene.cube_size / 2.0
    corners = (Tc[:3, :3] @ (h * _CUBE_CORNERS).T).T + Tc[:3, 3]
    cam = scene.T_base_camera[:3, 3]
    for idx, n_local in _CUBE_FACES:
        n = Tc[:3, :3] @ np.asarray(n_local)
        centre = corners[list(idx)].mean(axis=0)
        if n @ (cam - centre) <= 0:
            continue
        shade = 0.55 + 0.45 * abs(n @ (cam - centre)) / np.linalg.norm(cam - centre)
        colour = tuple(int(c * shade) for c in scene.cube_colour_bgr)
        poly = np.round(_project(K_hi, T_cb, corners[list(idx)]) * 16).astype(np.int32)
        cv2.fillConvexPoly(canvas, poly, colour, lineType=cv2.LINE_8, shift=4)
    top = np.array([[-h, h, h], [h, h, h], [h, -h, h], [-h, -h, h]], np.float64)
    top_w = (Tc[:3, :3] @ top.T).T + Tc[:3, 3]
    if Tc[:3, 2] @ (cam - top_w.mean(axis=0)) > 0:
        tex = _marker_texture(scene.dictionary, scene.object_marker_id, scene.object_marker_size, scene.cube_size)
        _warp_face(canvas, tex, _project(K_hi, T_cb, top_w))

    bgr = cv2.resize(canvas, (scene.width, scene.height), interpolation=cv2.INTER_AREA) if S > 1 else canvas
    if noise_std > 0:
        rng = np.random.default_rng() if rng is None else rng
        noisy = bgr.astype(np.float32) + rng.normal(0.0, noise_std, bgr.shape).astype(np.float32)
        bgr = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
    depth = _render_depth(scene)
    depth_mm = np.where(np.isfinite(depth) & (depth < 65.0), np.round(depth * 1000.0), 0).astype(np.uint16)
    return bgr, depth_mm
