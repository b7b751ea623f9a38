"""Transfer check in the spirit of Section 4.3: the object position comes from perception.

The paper transfers the policies (trained on ground-truth states) to the real UR5 and
feeds them the cube position measured by the D435i + ArUco pipeline. Here the "real"
side is the simulator's rendered camera: :class:`PerceivedObjectObservation` replaces the
object slots of every observation with the estimate of an :class:`ObjectEstimator`:

* :class:`PerceptionEstimator`: ``env.render_rgbd()`` -> ``perception.ObjectLocalizer``
  (camera extrinsics calibrated from the calibration marker on the first frame(s), as the
  paper calibrates with an ArUco code);
* :class:`GroundTruthEstimator`: the true position (tests the plumbing; a policy must
  score exactly as without the wrapper).

When the marker is not found (occluded by the gripper, out of view) the last estimate of
the episode is kept; before any detection the true value is used and counted as a miss.
The wrapper records the detection rate and the mean estimate error.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from klsac_bench.config import TransferSpec

__all__ = [
    "DEFAULT_OBJECT_SLICE",
    "GroundTruthEstimator",
    "ObjectEstimator",
    "PerceivedObjectObservation",
    "PerceptionEstimator",
    "evaluate_policy",
    "evaluate_transfer",
    "frame_to_arrays",
    "object_slice_of",
]

#: Paper layout (Section 4.2.1): s = [theta (6), gripper g (3), object b (3), target y (3), ...]
DEFAULT_OBJECT_SLICE = slice(9, 12)


def object_slice_of(env: gym.Env) -> slice:
    """Observation slots of the object position: ``object_obs_slice`` of the env (any
    wrapper level), else :data:`DEFAULT_OBJECT_SLICE`."""
    for attr in ("object_obs_slice", "OBJECT_OBS_SLICE"):
        try:
            value = env.get_wrapper_attr(attr)
        except AttributeError:
            continue
        if isinstance(value, slice):
            return value
        if isinstance(value, tuple | list) and len(value) == 2:
            return slice(int(value[0]), int(value[1]))
    return DEFAULT_OBJECT_SLICE


class ObjectEstimator(Protocol):
    """Estimates the object position (observation units) of the env's current state."""

    def reset(self, env: gym.Env) -> None: ...

    def __call__(self, env: gym.Env, obs: np.ndarray) -> np.ndarray | None: ...


class GroundTruthEstimator:
    """Returns the true object position (the observation's own slots)."""

    def __init__(self, object_slice: slice = DEFAULT_OBJECT_SLICE) -> None:
        self.object_slice = object_slice

    def reset(self, env: gym.Env) -> None:
        return None

    def __call__(self, env: gym.Env, obs: np.ndarray) -> np.ndarray | None:
        return np.array(obs[self.object_slice], dtype=float)


class PerceivedObjectObservation(gym.ObservationWrapper):
    """Replace the object slots of each observation by ``estimator``'s estimate.

    Attributes (statistics since construction):
        n_frames: observations processed; n_detected: of those with a fresh estimate;
        errors: Euclidean estimate errors of the detected frames.
    """

    def __init__(self, env: gym.Env, estimator: ObjectEstimator,
                 object_slice: slice | None = None) -> None:
        super().__init__(env)
        self.estimator = estimator
        self.object_slice = object_slice if object_slice is not None else object_slice_of(env)
        self._last: np.ndarray | None = None
        self.n_frames = 0
        self.n_detected = 0
        self.errors: list[float] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._last = None
        self.estimator.reset(self.env)
        return self.observation(obs), info

    def observation(self, observation: Any) -> Any:
        obs = np.array(observation, copy=True)
        truth = np.array(obs[self.object_slice], dtype=float)
        est = self.estimator(self.env, observation)
        self.n_frames += 1
        if est is not None:
            est = np.asarray(est, dtype=float).reshape(truth.shape)
            self.n_detected += 1
            self.errors.append(float(np.linalg.norm(est - truth)))
            self._last = est
        value = self._last if self._last is not None else truth
        obs[self.object_slice] = value.astype(obs.dtype)
        return obs

    @property
    def detection_rate(self) -> float:
        return self.n_detected / self.n_frames if self.n_frames else float("nan")


def _as_intrinsics(value: Any, width: int, height: int) -> Any:
    from perception.conversions import CameraIntrinsics

    if isinstance(value, CameraIntrinsics):
        return value
    K = np.asarray(value, dtype=np.float64).reshape(3, 3)
    return CameraIntrinsics(K=K, width=width, height=height)


def _get(frame: Any, *names: str) -> Any:
    for n in names:
        value = frame.get(n) if isinstance(frame, Mapping) else getattr(frame, n, None)
        if value is not None:
            return value
    return None


def frame_to_arrays(frame: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """``(bgr uint8, depth metres float32 with NaN = invalid, K 3x3, T_base_camera or None)``
    from an ``RGBDFrame`` (``rgb``, ``depth_mm``, ``K``, ``T_base_camera``), a mapping with
    the same keys (or ``depth_m`` in metres), or a tuple ``(rgb, depth_m, K)``."""
    T: np.ndarray | None = None
    if isinstance(frame, tuple):
        rgb, depth_m, K = frame[:3]
        depth = np.asarray(depth_m, dtype=np.float32)
    else:
        rgb, K = _get(frame, "rgb"), _get(frame, "K", "intrinsics")
        mm = _get(frame, "depth_mm")
        if mm is not None:
            depth = np.asarray(mm, dtype=np.float32) * np.float32(1e-3)
        else:
            d = _get(frame, "depth_m", "depth")
            depth = np.asarray(d() if callable(d) else d, dtype=np.float32)
        T = _get(frame, "T_base_camera")
    depth = np.where(depth > 0, depth, np.nan).astype(np.float32)
    bgr = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[..., ::-1])
    return bgr, depth, np.asarray(K, dtype=np.float64), None if T is None else np.asarray(T)


class PerceptionEstimator:
    """``env.render_rgbd()`` + ``perception.localization.ObjectLocalizer`` (Section 4.3).

    Marker ids/sizes, the cube size and the calibration marker pose come from the env's
    config (``env.unwrapped.cfg``: ``object_marker_id``, ``object_marker_size``,
    ``object_size``, ``calibration_marker_*``, ``aruco_dictionary``) unless overridden.

    Args:
        extrinsics: ``marker`` (camera pose calibrated from the calibration marker with
            ``CameraCalibrator``, as the paper does with an ArUco code) or ``frame`` (the
            simulator's exact ``T_base_camera``; isolates the object measurement error).
        calibration_frames: frames averaged by ``CameraCalibrator`` (static camera).
        width, height: render resolution (``None``: the env's configured camera).
        localizer: extra ``ObjectLocalizer`` keyword arguments.
    """

    def __init__(self, extrinsics: str = "marker", calibration_frames: int = 1,
                 width: int | None = None, height: int | None = None,
                 localizer: Mapping[str, Any] | None = None) -> None:
        if extrinsics not in ("marker", "frame"):
            raise ValueError(f"transfer.perception.extrinsics: marker or frame, got {extrinsics!r}")
        self.extrinsics = extrinsics
        self.calibration_frames = calibration_frames
        self.size = (width, height)
        self.localizer_kwargs = dict(localizer or {})
        self._localizer: Any = None
        self._calibrator: Any = None
        self.calibration_failures = 0

    def _setup(self, env: gym.Env) -> None:
        from klsac_common.geometry import make_transform, rotation_about_z
        from perception.localization import CameraCalibrator, ObjectLocalizer

        cfg = getattr(env.unwrapped, "cfg", None)
        kw: dict[str, Any] = {}
        if cfg is not None:
            yaw = float(getattr(cfg, "calibration_marker_yaw", 0.0))
            kw = {
                "object_marker_id": int(cfg.object_marker_id),
                "object_marker_size_m": float(cfg.object_marker_size),
                "object_centre_offset_m": 0.5 * float(cfg.object_size),
                "calibration_marker_id": int(cfg.calibration_marker_id),
                "calibration_marker_size_m": float(cfg.calibration_marker_size),
                "T_base_calibration_marker": make_transform(
                    rotation_about_z(yaw), np.asarray(cfg.calibration_marker_position, float)),
                "dictionary": str(cfg.aruco_dictionary),
            }
        kw.update(self.localizer_kwargs)
        self._localizer = ObjectLocalizer(**kw)
        self._calibrator = CameraCalibrator(n_frames=self.calibration_frames)

    def _render(self, env: gym.Env) -> Any:
        w, h = self.size
        base: Any = env.unwrapped
        frame = base.render_rgbd(w, h) if (w or h) else base.render_rgbd()
        return frame_to_arrays(frame)

    def reset(self, env: gym.Env) -> None:
        if self._localizer is None:
            self._setup(env)

    def _camera_pose(self, detections: Any, depth: np.ndarray, intr: Any,
                     T_frame: np.ndarray | None) -> np.ndarray | None:
        from perception.errors import PerceptionError

        if self.extrinsics == "frame":
            return T_frame
        if not self._calibrator.calibrated:
            try:
                self._calibrator.add(self._localizer.calibration_sample(detections, depth, intr))
            except PerceptionError:
                self.calibration_failures += 1
                return None
        return self._calibrator.T_base_camera

    def __call__(self, env: gym.Env, obs: np.ndarray) -> np.ndarray | None:
        from perception.errors import PerceptionError

        if self._localizer is None:
            self._setup(env)
        bgr, depth, K, T_frame = self._render(env)
        intr = _as_intrinsics(K, depth.shape[1], depth.shape[0])
        detections = self._localizer.detect(bgr)
        T_base_camera = self._camera_pose(detections, depth, intr, T_frame)
        if T_base_camera is None:
            return None
        try:
            pose = self._localizer.locate_object(detections, depth, intr, T_base_camera)
        except PerceptionError:
            return None
        return np.asarray(pose.position, dtype=float)


def evaluate_policy(env: gym.Env, policy: Any, seeds: list[int]) -> dict[str, float]:
    """Roll out ``policy`` (an ``EpisodicPolicy``) for one episode per seed; success =
    ``info["success"]`` at the end of the episode."""
    succ, dist, rets = [], [], []
    for s in seeds:
        obs, info = env.reset(seed=s)
        policy.reset()
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs, info))
            ret += float(r)
            done = term or trunc
        succ.append(bool(info.get("success", False)))
        dist.append(float(info.get("dist_object_gripper", np.nan)))
        rets.append(ret)
    return {"success_rate": float(np.mean(succ)), "final_distance": float(np.nanmean(dist)),
            "return": float(np.mean(rets))}


def make_estimator(spec: TransferSpec, object_slice: slice) -> ObjectEstimator:
    if spec.source == "ground_truth":
        return GroundTruthEstimator(object_slice)
    return PerceptionEstimator(**spec.perception)


def evaluate_transfer(adapter: Any, make_env: Callable[[], gym.Env], spec: TransferSpec,
                      seed: int) -> dict[str, Any]:
    """Evaluate the adapter's final policy with true and with perceived object positions
    on the same ``spec.episodes`` env seeds."""
    seeds = [spec.seed_offset + 1000 * seed + i for i in range(spec.episodes)]
    env = make_env()  # one env for both passes (env construction is the costly part)
    try:
        gt = evaluate_policy(env, adapter.policy(env, spec.deterministic), seeds)
        wrapped = PerceivedObjectObservation(env, make_estimator(spec, object_slice_of(env)))
        perceived = evaluate_policy(wrapped, adapter.policy(wrapped, spec.deterministic), seeds)
    finally:
        env.close()
    perceived["detection_rate"] = wrapped.detection_rate
    perceived["estimate_error"] = float(np.mean(wrapped.errors)) if wrapped.errors else float("nan")
    return {"source": spec.source, "episodes": spec.episodes, "ground_truth": gt,
            "perceived": perceived}
