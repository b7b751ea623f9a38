"""Rigid-transform helpers."""

from __future__ import annotations

import numpy as np
import pytest

from klsac_common.geometry import (
    average_transforms,
    invert_transform,
    make_transform,
    pose_to_transform,
    quaternion_to_rotation,
    rotation_about_z,
    rotation_angle,
    rotation_to_quaternion,
    transform_to_pose,
    yaw_of,
)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quaternion_to_rotation(q / np.linalg.norm(q))


def test_quaternion_round_trip_many() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        R = _random_rotation(rng)
        q = rotation_to_quaternion(R)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-12)
    # the four Shepperd branches
    for R in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        np.testing.assert_allclose(quaternion_to_rotation(rotation_to_quaternion(R)), R, atol=1e-12)


def test_known_quaternion() -> None:
    q = rotation_to_quaternion(rotation_about_z(np.pi / 2))
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


def test_invalid_quaternion() -> None:
    with pytest.raises(ValueError):
        quaternion_to_rotation([0, 0, 0, 0])
    with pytest.raises(ValueError):
        pose_to_transform([0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError):
        pose_to_transform([0, 0, float("nan"), 0, 0, 0, 1])


def test_inverse_and_pose_round_trip() -> None:
    rng = np.random.default_rng(1)
    T = make_transform(_random_rotation(rng), rng.normal(size=3))
    np.testing.assert_allclose(T @ invert_transform(T), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(pose_to_transform(transform_to_pose(T)), T, atol=1e-12)


def test_yaw_and_angle() -> None:
    assert yaw_of(rotation_about_z(0.7)) == pytest.approx(0.7)
    assert rotation_angle(rotation_about_z(0.1), rotation_about_z(-0.2)) == pytest.approx(0.3)


def test_average_transforms() -> None:
    rng = np.random.default_rng(2)
    R0 = _random_rotation(rng)
    samples = []
    for _ in range(50):
        noise = quaternion_to_rotation([*rng.normal(scale=0.005, size=3), 1.0])
        samples.append(make_transform(noise @ R0, [1.0, 2.0, 3.0] + rng.normal(scale=0.001, size=3)))
    # the same rotations with flipped quaternion signs must average identically
    avg = average_transforms(samples)
    assert rotation_angle(avg[:3, :3], R0) < 0.003
    np.testing.assert_allclose(avg[:3, 3], [1, 2, 3], atol=1e-3)
    np.testing.assert_allclose(average_transforms([samples[0]]), samples[0], atol=1e-12)
    with pytest.raises(ValueError):
        average_transforms([])
