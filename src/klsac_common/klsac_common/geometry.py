"""Rigid-transform helpers (numpy only), the one home of every node's pose and quaternion conversions.

Conventions: ``T_a_b`` is the 4x4 homogeneous transform that maps points expressed in frame
``b`` into frame ``a`` (``p_a = T_a_b @ p_b``). Quaternions are ``(x, y, z, w)`` as in
``geometry_msgs/Quaternion``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "average_transforms",
    "invert_transform",
    "make_transform",
    "pose_to_transform",
    "quaternion_to_rotation",
    "rotation_angle",
    "rotation_to_quaternion",
    "rotation_about_z",
    "transform_to_pose",
    "yaw_of",
]


def make_transform(R: np.ndarray, t: Sequence[float] | np.ndarray) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (``R^T, -R^T t``)."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def rotation_to_quaternion(R: ArrayLike) -> np.ndarray:
    """Rotation matrix to a unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (Shepperd)."""
    m = np.asarray(R, dtype=np.float64).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0.0 else q


def quaternion_to_rotation(q: ArrayLike) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` (normalised here) to a rotation matrix.

    Raises:
        ValueError: not 4 numbers, or a zero or non-finite quaternion.
    """
    v = np.asarray(q, dtype=np.float64).reshape(-1)
    if v.shape != (4,):
        raise ValueError(f"quaternion must be 4 numbers (x, y, z, w), got {v.size}")
    x, y, z, w = (float(c) for c in v)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"invalid quaternion {tuple(v.tolist())}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_to_transform(pose: Sequence[float]) -> np.ndarray:
    """``[x, y, z, qx, qy, qz, qw]`` to a 4x4 transform.

    Raises:
        ValueError: not 7 numbers, or an invalid quaternion.
    """
    values = [float(v) for v in pose]
    if len(values) != 7 or not np.all(np.isfinite(values)):
        raise ValueError(f"pose must be 7 finite numbers [x, y, z, qx, qy, qz, qw], got {values}")
    return make_transform(quaternion_to_rotation(values[3:]), values[:3])


def transform_to_pose(T: np.ndarray) -> list[float]:
    """4x4 transform to ``[x, y, z, qx, qy, qz, qw]``."""
    return [*map(float, T[:3, 3]), *map(float, rotation_to_quaternion(T[:3, :3]))]


def rotation_about_z(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` radians about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(R: np.ndarray) -> float:
    """Heading of the rotated x axis in the xy plane, ``atan2(R[1,0], R[0,0])`` (radians)."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (radians) of the relative rotation ``R_a^T R_b``."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def average_transforms(transforms: Sequence[np.ndarray]) -> np.ndarray:
    """Mean of rigid transforms: arithmetic mean translation, quaternion mean rotation.

    The rotation is the eigenvector of the largest eigenvalue of ``sum q q^T`` (Markley et al.,
    "Averaging quaternions", J. Guidance 2007), which is sign-invariant and optimal in the
    chordal sense.

    Raises:
        ValueError: empty input.
    """
    if len(transforms) == 0:
        raise ValueError("cannot average zero transforms")
    t = np.mean([T[:3, 3] for T in transforms], axis=0)
    Q = np.array([rotation_to_quaternion(T[:3, :3]) for T in transforms])
    _, vecs = np.linalg.eigh(Q.T @ Q)
    return make_transform(quaternion_to_rotation(vecs[:, -1]), t)
