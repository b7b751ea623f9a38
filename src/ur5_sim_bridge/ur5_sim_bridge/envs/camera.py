"""Pinhole camera maths of the simulated RealSense D435i (pure numpy, no pybullet).

Conventions
-----------
* ``T_base_camera`` is the pose of the *optical* frame (x right, y down, z forward, as
  ``camera_color_optical_frame`` of realsense-ros) in base_link.
* ``K`` matches the rendered images: ``fx = P[0,0] W/2``, ``fy = P[1,1] H/2`` (P the
  OpenGL projection) and principal point ``cx = W/2``, ``cy = H/2 - 1`` in OpenCV's
  convention (pixel centres at integer coordinates). The OpenGL-centre value would be
  ``(W/2 - 0.5, H/2 - 0.5)``, but pybullet's TinyRenderer samples pixel (column i, row r)
  at the ideal image point (i - 0.5, r + 0.5); the half-pixel shift is measured by
  ``tests/sim/test_camera.py`` (edges of a rendered marker).
* Depth is the z coordinate in the optical frame (what ``aligned_depth_to_color`` holds),
  16-bit millimetres, 0 where nothing was hit (beyond the far plane).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RGBDFrame",
    "depth_buffer_to_metres",
    "depth_buffer_to_mm",
    "intrinsics",
    "look_at",
    "opengl_projection",
    "opengl_view",
    "project",
]

#: Optical frame -> OpenGL camera frame (x right, y up, z backwards).
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class RGBDFrame:
    """One rendered, aligned RGB-D frame.

    Attributes:
        rgb: uint8 (H, W, 3), RGB order.
        depth_mm: uint16 (H, W), z-depth in millimetres aligned to ``rgb``; 0 = no return.
        K: float64 (3, 3) intrinsics of both images.
        T_base_camera: float64 (4, 4) pose of the optical frame in base_link.
        width, height: image size in pixels.
    """

    rgb: NDArray[np.uint8]
    depth_mm: NDArray[np.uint16]
    K: NDArray[np.float64]
    T_base_camera: NDArray[np.float64]
    width: int
    height: int

    def depth_m(self) -> NDArray[np.float64]:
        """Depth in metres (0 where invalid)."""
        return self.depth_mm.astype(np.float64) * 1e-3


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> NDArray[np.float64]:
    """Optical-frame pose (4x4, in the frame of ``eye``/``target``) of a camera at ``eye``
    looking at ``target``; image "up" as close to ``up`` as possible."""
    e = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - e
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise ValueError("camera up vector is parallel to the viewing direction")
    x /= n
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, e
    return t


def intrinsics(width: int, height: int, fov_y_deg: float) -> NDArray[np.float64]:
    """3x3 intrinsics of a TinyRenderer image with vertical field of view ``fov_y_deg``
    (square pixels; principal point see the module docstring)."""
    f = 0.5 * height / np.tan(np.deg2rad(fov_y_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0 - 1.0], [0.0, 0.0, 1.0]])


def opengl_view(t_base_camera: ArrayLike) -> list[float]:
    """pybullet view matrix (column-major 16 floats) for an optical-frame pose."""
    t = np.asarray(t_base_camera, dtype=np.float64)
    view = _OPTICAL_TO_GL @ np.linalg.inv(t)
    return [float(v) for v in view.T.reshape(16)]


def opengl_projection(width: int, height: int, fov_y_deg: float, near: float, far: float) -> list[float]:
    """pybullet projection matrix (column-major), equal to ``computeProjectionMatrixFOV``."""
    f = 1.0 / np.tan(np.deg2rad(fov_y_deg) / 2.0)
    aspect = width / height
    p = np.zeros((4, 4))
    p[0, 0] = f / aspect
    p[1, 1] = f
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return [float(v) for v in p.T.reshape(16)]


def depth_buffer_to_metres(buf: ArrayLike, near: float, far: float) -> NDArray[np.float64]:
    """OpenGL depth buffer [0, 1] -> z-depth [m]: ``far*near / (far - (far-near)*d)``."""
    d = np.asarray(buf, dtype=np.float64)
    return far * near / (far - (far - near) * d)


def depth_buffer_to_mm(buf: ArrayLike, near: float, far: float) -> NDArray[np.uint16]:
    """Depth buffer -> uint16 millimetres, 0 where the ray hit nothing (at the far plane)."""
    z = depth_buffer_to_metres(buf, near, far)
    mm = np.rint(z * 1000.0)
    invalid = (np.asarray(buf) >= 1.0 - 1e-7) | (mm > np.iinfo(np.uint16).max)
    mm[invalid] = 0
    return mm.astype(np.uint16)


def project(points_base: ArrayLike, K: ArrayLike, t_base_camera: ArrayLike) -> NDArray[np.float64]:
    """Project base_link points (N, 3) to pixel coordinates (N, 2) (u right, v down)."""
    pts = np.atleast_2d(np.asarray(points_base, dtype=np.float64))
    t = np.linalg.inv(np.asarray(t_base_camera, dtype=np.float64))
    pc = pts @ t[:3, :3].T + t[:3, 3]
    uvw = pc @ np.asarray(K, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:3]
