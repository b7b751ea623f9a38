"""Domain randomisation of the grasp tasks: the ways a real cell differs from the simulator.

:class:`RandomizationConfig` (one YAML section, ``randomization:``; every field off by
default, and off leaves the env bit-identical) lists the perturbations; :class:`RandomizedEnv`
(a ``gymnasium.Wrapper`` of :class:`~.grasp_env.UR5GraspEnv`) applies them. Per episode, at
``reset``, it draws from its own generator (seeded from the reset seed: the same seed gives
the same perturbation and the same layout):

================================  =============================================  ===========================================
field                              what changes                                   real-world source of the default range
================================  =============================================  ===========================================
``object_mass_scale``             cube mass x U(lo, hi) (pybullet dynamics)       an unknown payload; ``preset("cell")``: x0.5-2
``object_friction_scale``         cube lateral friction x U(lo, hi)              material / dust / gripper pads: x0.5-1.5
``object_size_scale``             cube edge x U(lo, hi) (collision + visual)     the cell's cube is not the 4 cm CAD cube: +-10 %
``table_height_offset``           table top, cube and target z + U(lo, hi) [m]   table / base calibration: +-1 cm
``joint_offset``                  measured joints = true + U(-j, j) per joint    kinematic calibration error (UR5 repeatability is
                                  (what the policy sees, incl. the gripper       +-0.1 mm, but the nominal DH model vs the real arm
                                  position by forward kinematics; increments     differ by up to ~0.01 rad per joint)
                                  act on the true joints)
``action_latency``                a command reaches the controller U(lo, hi) s   DDS + ur_robot_driver (500 Hz on an e-Series,
                                  after its state was measured (whole physics    125 Hz on a CB3) + the policy's compute:
                                  steps of 4.2 ms): the previous command runs    4-17 ms of the 41.7 ms control step
                                  on meanwhile and each command finishes that
                                  late, so the next state lags the command
``object_position_noise``         observed cube position + N(0, s^2) per step    marker detection jitter; ``benchmarks/results/
                                  and axis [m]                                   perception.md`` measures ~1 mm in simulation,
                                                                                 a D435i at 0.6 m adds depth noise (~2 % of range
                                                                                 RMS at 1 m): 2 mm
``object_position_bias``          observed cube position + N(0, s^2) per         hand-eye (extrinsic) calibration residual of the
                                  episode and axis [m]                           camera: 3 mm
``camera_pose_error``             ``(s_t, s_r)``: the camera sits at its         the same residual in its geometric form: an
                                  believed pose moved by N(0, s_t^2) [m] and     ArUco-board hand-eye calibration leaves ~1-3 mm
                                  rotated by N(0, s_r^2) [rad] per axis of its   and 0.1-0.3 deg; ``preset("cell_camera")``:
                                  optical frame, per episode: the rendered       (2 mm, 0.003 rad), in place of the bias (not in
                                  frames come from there, and the observed cube  ``preset("cell")``, whose tables predate it)
                                  is the true one seen through that error
                                  (``believed * true^-1``)
================================  =============================================  ===========================================

The observation noise, bias and joint offset change only what the policy observes; reward,
grasp, success and contacts are the simulator's truth, as on a real cell where success is
what happens to the cube. With ``EnvConfig.observe_camera_gripper`` the state's gripper
centre is seen by the camera as the cube is (a marker on the gripper): the camera error, the
bias and a noise draw of its own apply to it, the joint offset does not; while the marker is
out of view or turned away (``task.marker_visible``; at the home pose the gripper is at the
image's edge) it is the kinematics of the measured joints corrected by the last sighting
(``task.CameraGripper``, as ``policy_node`` builds it). The camera pose error also moves the rendered camera
(``EpisodePhysics.camera_delta``), so a localiser on the rendered frames over topics
(``sim_node randomization:=...``, ``benchmarks/sim2real_topics.py``) meets the same error the
in-process observation applies in closed form.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NoReturn, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from . import task
from .kinematics import fk_flange, gripper_centre, rpy_transform

__all__ = [
    "PERTURBATIONS", "PRESETS", "EpisodeDraw", "EpisodePhysics", "PrivilegedExpert", "RandomizationConfig",
    "RandomizedEnv", "camera_delta_transform", "camera_error_map", "draw_episode", "episode_rng", "load_randomization",
    "observed_through_camera_error", "preset",
]

Range = tuple[float, float]


@dataclass(frozen=True)
class EpisodePhysics:
    """Physical parameters of one episode that differ from :class:`~.config.EnvConfig`
    (``UR5GraspEnv.set_episode_physics``; the scene builds the episode with them)."""

    object_mass: float
    object_friction: float
    object_size: float
    table_height_offset: float = 0.0
    latency_substeps: int = 0
    #: the camera's true pose = believed pose * this motion in its optical frame:
    #: (tx, ty, tz) [m], rotation vector (rx, ry, rz) [rad]
    camera_delta: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _fail(name: str, msg: str) -> NoReturn:
    raise ValueError(f"randomization.{name}: {msg}")


@dataclass(frozen=True)
class RandomizationConfig:
    """Ranges of the perturbations (module docstring); the defaults perturb nothing."""

    object_mass_scale: Range = (1.0, 1.0)
    object_friction_scale: Range = (1.0, 1.0)
    object_size_scale: Range = (1.0, 1.0)
    table_height_offset: Range = (0.0, 0.0)
    joint_offset: float = 0.0
    action_latency: Range = (0.0, 0.0)
    object_position_noise: float = 0.0
    object_position_bias: float = 0.0
    camera_pose_error: Range = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name, low in (("object_mass_scale", 0.05), ("object_friction_scale", 0.05),
                          ("object_size_scale", 0.5)):
            r = getattr(self, name)
            if len(r) != 2 or not (low <= float(r[0]) <= float(r[1]) <= 1.0 / low):
                _fail(name, f"must be (lo, hi) with {low} <= lo <= hi <= {1.0 / low:g}, got {r!r}")
        lo, hi = self.table_height_offset
        if not (-0.05 <= lo <= hi <= 0.05):
            _fail("table_height_offset", f"must be (lo, hi) with -0.05 <= lo <= hi <= 0.05 m, got {(lo, hi)!r}")
        if not (0.0 <= self.joint_offset <= 0.1):
            _fail("joint_offset", f"must be in [0, 0.1] rad, got {self.joint_offset!r}")
        lo, hi = self.action_latency
        if not (0.0 <= lo <= hi <= 0.04):
            _fail("action_latency", f"must be (lo, hi) with 0 <= lo <= hi <= 0.04 s (a control step), got {(lo, hi)!r}")
        for name in ("object_position_noise", "object_position_bias"):
            if not (0.0 <= getattr(self, name) <= 0.05):
                _fail(name, f"must be in [0, 0.05] m, got {getattr(self, name)!r}")
        cam = self.camera_pose_error
        if len(cam) != 2 or not (0.0 <= float(cam[0]) <= 0.05 and 0.0 <= float(cam[1]) <= 0.1):
            _fail("camera_pose_error", f"must be (position sigma in [0, 0.05] m, rotation sigma in [0, 0.1] rad), "
                                       f"got {cam!r}")

    @property
    def enabled(self) -> bool:
        return self != RandomizationConfig()

    @property
    def physics(self) -> bool:
        """Does any per-episode physical parameter vary?"""
        return (self.object_mass_scale, self.object_friction_scale, self.object_size_scale,
                self.table_height_offset, self.action_latency, self.camera_pose_error) != (
                    (1.0, 1.0), (1.0, 1.0), (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> RandomizationConfig:
        """From a YAML mapping (unknown keys raise ValueError naming them)."""
        data = dict(data or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown randomization field(s): {', '.join(unknown)} (known: {', '.join(sorted(names))})")
        kwargs: dict[str, Any] = {k: tuple(float(x) for x in v) if isinstance(v, (list, tuple)) else v
                                  for k, v in data.items()}
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}

    def without_object_observation(self) -> RandomizationConfig:
        """This config without the synthetic cube-position noise and bias: what ``sim_node``
        applies, where a localiser on rendered frames makes the observation's error itself
        (the camera pose error stays: sim_node renders from the moved camera)."""
        return dataclasses.replace(self, object_position_noise=0.0, object_position_bias=0.0)

    def true_cube(self) -> RandomizationConfig:
        """The same worlds (every draw the same) with the cube observed where it is: no noise,
        no bias, no camera pose error."""
        return dataclasses.replace(self.without_object_observation(), camera_pose_error=(0.0, 0.0))

    def only(self, name: str) -> RandomizationConfig:
        """This config with every perturbation but ``name`` switched off."""
        if name not in {f.name for f in fields(self)}:
            raise ValueError(f"unknown randomization field {name!r}")
        return dataclasses.replace(RandomizationConfig(), **{name: getattr(self, name)})

    def without(self, name: str) -> RandomizationConfig:
        """This config with ``name`` switched off and every other perturbation kept (the
        leave-one-out condition: what the others cost together). The world of a reset seed
        keeps its physics draws; switching off ``joint_offset`` or ``object_position_bias``
        leaves the later draws (bias, camera) of a different realisation."""
        if name not in {f.name for f in fields(self)}:
            raise ValueError(f"unknown randomization field {name!r}")
        return dataclasses.replace(self, **{name: getattr(RandomizationConfig(), name)})


#: The perturbations of ``preset("cell")``, in the order of the module table.
PERTURBATIONS = tuple(f.name for f in fields(RandomizationConfig))


#: The preset names of :func:`preset`.
PRESETS = ("none", "cell", "cell_camera")


def preset(name: str) -> RandomizationConfig:
    """``"none"``, ``"cell"`` (every perturbation at the range of the module table but the
    camera pose error) or ``"cell_camera"`` (``cell`` with the camera pose error in place of
    the cube-position bias: the extrinsic residual in its geometric form)."""
    if name == "none":
        return RandomizationConfig()
    if name in ("cell", "cell_camera"):
        cell = RandomizationConfig(
            object_mass_scale=(0.5, 2.0), object_friction_scale=(0.5, 1.5), object_size_scale=(0.9, 1.1),
            table_height_offset=(-0.01, 0.01), joint_offset=0.01, action_latency=(0.004, 0.017),
            object_position_noise=0.002, object_position_bias=0.003,
        )
        if name == "cell":
            return cell
        return dataclasses.replace(cell, object_position_bias=0.0, camera_pose_error=(0.002, 0.003))
    raise ValueError(f"unknown randomization preset {name!r} ({', '.join(PRESETS)})")


def load_randomization(spec: str, base: Path | None = None) -> RandomizationConfig:
    """A :class:`RandomizationConfig` from a preset name (``""``/``"none"``, :data:`PRESETS`) or a
    YAML file (relative paths against ``base``, default the working directory) holding a
    ``randomization:`` mapping (or the mapping itself). Errors name the file and the field."""
    if not spec or spec in PRESETS:
        return preset(spec or "none")
    import yaml

    path = Path(spec)
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise ValueError(f"randomization: {spec!r} is neither a preset ({', '.join(PRESETS)}) nor a YAML file")
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    if not isinstance(data, dict):
        raise ValueError(f"randomization: {path} must hold a mapping")
    section = data.get("randomization", data)
    if not isinstance(section, dict):
        raise ValueError(f"randomization: {path}: 'randomization' must be a mapping")
    return RandomizationConfig.from_dict(section)


def episode_rng(seed: int) -> np.random.Generator:
    """The perturbation generator of the episode reset with ``seed``: the in-process
    :class:`RandomizedEnv` and ``sim_node`` draw the same world from the same reset seed."""
    return np.random.default_rng([int(seed), 0x5EED])


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's perturbation (:func:`draw_episode`)."""

    physics: EpisodePhysics
    joint_offset: NDArray[np.float64]
    object_position_bias: NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self.physics), "joint_offset": self.joint_offset.tolist(),
                "object_position_bias": self.object_position_bias.tolist()}


def draw_episode(cfg: RandomizationConfig, nominal: Any, rng: np.random.Generator) -> EpisodeDraw:
    """Draw one episode's perturbation under ``cfg`` around the env config ``nominal``
    (``EnvConfig``: cube mass, friction, size, substeps, physics step). The order of the
    draws is fixed (physics, joint offset, bias, camera): a field switched off draws nothing
    after the physics, so the physical world of a seed does not depend on the observation
    fields, and a field added later (the camera) leaves the earlier draws of a seed as they were."""
    physics = EpisodePhysics(
        object_mass=nominal.object_mass * float(rng.uniform(*cfg.object_mass_scale)),
        object_friction=nominal.object_friction * float(rng.uniform(*cfg.object_friction_scale)),
        object_size=nominal.object_size * float(rng.uniform(*cfg.object_size_scale)),
        table_height_offset=float(rng.uniform(*cfg.table_height_offset)),
        latency_substeps=min(nominal.substeps - 1,
                             int(round(float(rng.uniform(*cfg.action_latency)) / nominal.physics_time_step))),
    )
    offset = rng.uniform(-cfg.joint_offset, cfg.joint_offset, size=6) if cfg.joint_offset else np.zeros(6)
    bias = rng.normal(0.0, cfg.object_position_bias, size=3) if cfg.object_position_bias else np.zeros(3)
    s_t, s_r = (float(v) for v in cfg.camera_pose_error)
    if s_t or s_r:
        delta = rng.normal(0.0, [s_t] * 3 + [s_r] * 3)
        physics = dataclasses.replace(physics, camera_delta=tuple(float(v) for v in delta))  # type: ignore[arg-type]
    return EpisodeDraw(physics, offset, bias)


def camera_delta_transform(delta: Any) -> NDArray[np.float64]:
    """4x4 rigid motion of ``EpisodePhysics.camera_delta`` (translation, rotation vector;
    Rodrigues' formula)."""
    d = np.asarray(delta, dtype=np.float64)
    T = np.eye(4)
    r = d[3:]
    theta = float(np.linalg.norm(r))
    if theta > 0.0:
        k = r / theta
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        T[:3, :3] = np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)
    T[:3, 3] = d[:3]
    return T


def camera_error_map(T_believed: Any, delta: Any) -> NDArray[np.float64]:
    """4x4 map from where a point is to where a camera believed at ``T_believed`` but truly
    at ``T_believed * delta`` sees it (base frame): ``T_believed * delta^-1 * T_believed^-1``."""
    T = np.asarray(T_believed, dtype=np.float64)
    return T @ np.linalg.inv(camera_delta_transform(delta)) @ np.linalg.inv(T)


def observed_through_camera_error(b: Any, T_believed: Any, delta: Any) -> NDArray[np.float64]:
    """Where that camera sees the point ``b`` (:func:`camera_error_map`)."""
    M = camera_error_map(T_believed, delta)
    return M[:3, :3] @ np.asarray(b, dtype=np.float64) + M[:3, 3]


class RandomizedEnv(gym.Wrapper):
    """:class:`~.grasp_env.UR5GraspEnv` under :class:`RandomizationConfig` (module docstring).

    ``info["randomization"]`` at reset holds the episode's draw (mass, friction, size,
    table offset, joint offsets, observation bias); ``info["true_obs"]`` at every reset and
    step the unperturbed observation (for a :class:`PrivilegedExpert`).
    """

    def __init__(self, env: Any, config: RandomizationConfig, seed: int | None = None) -> None:
        super().__init__(env)
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._episode = EpisodeDraw(EpisodePhysics(0.0, 0.0, 0.0), np.zeros(6), np.zeros(3))
        self._camera_map: NDArray[np.float64] | None = None  # the episode's camera error, once per reset
        self._camera_gripper = task.CameraGripper()  # EnvConfig.observe_camera_gripper
        self._step_index = 0
        self._marker_view: tuple[NDArray[np.float64], ...] | None = None  # mount, camera pose, K

    @property
    def base(self) -> Any:
        return self.env.unwrapped

    @property
    def perturbation_rng(self) -> np.random.Generator:
        """The generator of the perturbations (reseeded by a seeded reset); its
        ``bit_generator.state`` is what a resumed training run restores."""
        return self._rng

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:  # the same reset seed: the same perturbation
            self._rng = episode_rng(seed)
        base = self.base
        draw = draw_episode(self.config, base.cfg, self._rng)
        base.set_episode_physics(draw.physics if self.config.physics else None)
        self._episode = draw
        self._camera_map = (camera_error_map(base.camera_pose(), draw.physics.camera_delta)
                            if any(self.config.camera_pose_error) else None)
        self._camera_gripper.reset()
        obs, info = self.env.reset(seed=seed, options=options)
        info = {**info, "randomization": draw.to_dict(), "true_obs": obs}
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, r, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), r, terminated, truncated, {**info, "true_obs": obs}

    def _observe(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        cfg = self.config
        M = self._camera_map
        if not (cfg.joint_offset or cfg.object_position_noise or cfg.object_position_bias or M is not None):
            return obs
        base = self.base
        offset = self._episode.joint_offset
        q_true = base.joint_positions()
        q = q_true + offset
        ts = base.task_state()
        b = self.seen_by_camera(base.object_pose()[0])
        obstacles = ts.obstacles if base.obstacles else None
        low, high = base.observation_space.low, base.observation_space.high
        g = self._camera_seen_gripper(q_true, q) if base.cfg.observe_camera_gripper else gripper_centre(q)
        # a set-point is in the encoders' frame too
        q, g = task.state_arm(base.cfg, q, g, base.joint_setpoint() + offset)
        return task.build_observation(q, g, b, ts.target, obstacles, low=low, high=high,
                                      last_action=base.last_action())

    def seen_by_camera(self, point: Any) -> NDArray[np.float64]:
        """Where the episode's camera sees ``point`` (base_link): through its pose error, plus
        the calibration bias and a jitter draw (the cube's marker, and the gripper's)."""
        p = np.asarray(point, dtype=np.float64)
        M = self._camera_map
        if M is not None:
            p = M[:3, :3] @ p + M[:3, 3]
        p = p + self._episode.object_position_bias
        if self.config.object_position_noise:
            p = p + self._rng.normal(0.0, self.config.object_position_noise, size=3)
        return p

    def _camera_seen_gripper(self, q_true: NDArray[np.float64], q_measured: NDArray[np.float64]) -> NDArray[np.float64]:
        """``EnvConfig.observe_camera_gripper``: the gripper's marker, seen as the cube is
        (:meth:`seen_by_camera`) when it is in view and turned to the camera
        (``task.marker_visible``), corrects the kinematics of the measured joints
        (``task.CameraGripper``, as ``policy_node`` does)."""
        base, cam = self.base, self._camera_gripper
        ecfg = base.cfg
        if self._marker_view is None:  # the configured camera and mount: fixed for the env's life
            self._marker_view = (rpy_transform(ecfg.gripper_marker_mount), base.camera_pose(),
                                 base.camera_intrinsics())
        T_mount, T_camera, K = self._marker_view
        self._step_index += 1
        cam.add_joints(self._step_index, q_measured)
        if task.marker_visible(fk_flange(q_true) @ T_mount, T_camera, K, ecfg.camera_width, ecfg.camera_height,
                               ecfg.gripper_marker_size):
            cam.sighting(self.seen_by_camera(gripper_centre(q_true)), self._step_index)
        return cam.gripper(q_measured)


class PrivilegedExpert:
    """A demonstrator that acts on the true state (``info["true_obs"]`` of
    :class:`RandomizedEnv`) while the transitions store what the policy will observe: the
    teacher of a real cell sees the cube, the recorded state is the sensors'. Its actions
    still run through the perturbed world (latency, mass, friction, size)."""

    def __init__(self, expert: Any) -> None:
        self.expert = expert

    def reset(self) -> None:
        self.expert.reset()

    def act(self, obs: Any, info: dict[str, Any] | None = None) -> Any:
        true = obs if info is None else info.get("true_obs", obs)
        return self.expert.act(true, info)
