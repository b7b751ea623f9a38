"""Transfer wrapper: ground truth is a no-op, missing estimates hold the last value, the
perception estimator localises the UR5 cube from rendered frames."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import klsac_bench.devenv  # noqa: F401 - registers the dev ids
from klsac_bench.adapters import resolve_expert
from klsac_bench.devenv import DEV_GRASP_ID, OBJECT_OBS_SLICE
from klsac_bench.transfer import (
    DEFAULT_OBJECT_SLICE,
    GroundTruthEstimator,
    PerceivedObjectObservation,
    evaluate_policy,
    frame_to_arrays,
    object_slice_of,
)


def _dev_env() -> gym.Env:
    return gym.make(DEV_GRASP_ID, max_episode_steps=20)


def test_object_slice_lookup() -> None:
    assert object_slice_of(_dev_env()) == OBJECT_OBS_SLICE
    assert object_slice_of(gym.make("Pendulum-v1")) == DEFAULT_OBJECT_SLICE


def test_ground_truth_wrapper_changes_nothing() -> None:
    seeds = [3, 4]
    plain = evaluate_policy(_dev_env(), resolve_expert(_dev_env()), seeds)
    wrapped_env = PerceivedObjectObservation(_dev_env(), GroundTruthEstimator(OBJECT_OBS_SLICE))
    wrapped = evaluate_policy(wrapped_env, resolve_expert(wrapped_env), seeds)
    assert wrapped == plain
    assert wrapped_env.detection_rate == 1.0 and max(wrapped_env.errors) == 0.0


class _EveryOther:
    """Detects on every other frame, with a fixed offset."""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, env: gym.Env) -> None:
        return None

    def __call__(self, env: gym.Env, obs: np.ndarray) -> np.ndarray | None:
        self.calls += 1
        return None if self.calls % 2 == 0 else np.asarray(obs[OBJECT_OBS_SLICE]) + 0.1


def test_missing_estimate_holds_last_value() -> None:
    env = PerceivedObjectObservation(_dev_env(), _EveryOther())
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(np.zeros(1, dtype=np.float32))  # call 2: no detection
    np.testing.assert_allclose(obs1[OBJECT_OBS_SLICE], obs0[OBJECT_OBS_SLICE])
    obs2, *_ = env.step(np.zeros(1, dtype=np.float32))  # call 3: fresh estimate
    assert not np.allclose(obs2[OBJECT_OBS_SLICE], obs0[OBJECT_OBS_SLICE])
    assert env.detection_rate == pytest.approx(2 / 3)
    np.testing.assert_allclose(env.errors, np.hypot(0.1, 0.1), rtol=1e-5)


def test_frame_to_arrays_accepts_tuple_and_mapping() -> None:
    rgb = np.zeros((4, 6, 3), dtype=np.uint8)
    rgb[..., 0] = 255
    K = np.array([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
    mm = np.full((4, 6), 500, dtype=np.uint16)
    mm[0, 0] = 0
    bgr, depth, K2, T = frame_to_arrays({"rgb": rgb, "depth_mm": mm, "K": K,
                                         "T_base_camera": np.eye(4)})
    assert bgr[0, 0].tolist() == [0, 0, 255] and np.isnan(depth[0, 0]) and depth[1, 1] == 0.5
    assert T is not None and np.array_equal(K2, K)
    _, depth_t, _, T_t = frame_to_arrays((rgb, mm * 1e-3, K))
    assert T_t is None and depth_t[1, 1] == pytest.approx(0.5)


def test_perception_estimator_on_ur5_render() -> None:
    pytest.importorskip("ur5_sim_bridge.envs")
    pytest.importorskip("perception.localization")
    from klsac_bench.transfer import PerceptionEstimator

    env = gym.make("klsac/UR5Grasp-v0")
    try:
        for extrinsics in ("marker", "frame"):
            est = PerceptionEstimator(extrinsics=extrinsics, width=320, height=240)
            obs, _ = env.reset(seed=1)
            value: Any = est(env, obs)
            assert value is not None
            assert np.linalg.norm(value - obs[DEFAULT_OBJECT_SLICE]) < 0.005
    finally:
        env.close()
