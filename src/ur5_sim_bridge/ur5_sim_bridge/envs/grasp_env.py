"""Gymnasium environments of the two grasping tasks of Lan et al. (2023), Section 4.2.

``UR5GraspEnv(obstacles=False)`` is ``klsac/UR5Grasp-v0`` (15-D state), ``obstacles=True``
is ``klsac/UR5GraspObstacles-v0`` (21-D state). Plain gymnasium, no ROS.

One control step (``step`` or ``set_joint_targets``):

1. the new joint target (current joints + ``action * max_joint_step``, or an absolute
   target) is clamped to the joint limits and to ``max_joint_step`` per joint;
2. ``substeps`` physics steps run with position targets interpolated linearly from the
   current joints to the new target (a straight line in joint space at <= pi rad/s); any
   contact of an arm or gripper link with the table or an obstacle is a collision;
3. grasp logic (no gripper action): when the gripper centre comes within
   ``grasp_radius`` of the cube centre the gripper closes (``grasp_substeps`` physics steps,
   arm held); the cube is then held by friction only. It counts as ``grasped`` while both
   fingers touch it; if it slips out the gripper reopens and re-arms once the gripper
   centre has left the grasp radius. A held cube that comes within ``success_tolerance`` of
   the target is released (``settle_substeps`` physics steps to stop the arm, then
   ``release_substeps`` opening); no re-grasp afterwards. With
   ``EnvConfig.gripper_control: "external"`` none of this happens by itself: the gripper
   closes and opens only on :meth:`UR5GraspEnv.command_gripper` (same physics, same
   ``grasped`` rule), as on a real cell where the gripper is an I/O call;
4. reward Eq. (26)/(27) and success from ``task`` (the functions the ROS nodes and the
   trainer use), ``terminated`` on
   collision, ``truncated`` after ``max_episode_steps``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from . import task
from .camera import RGBDFrame
from .config import EnvConfig, load_env_config
from .kinematics import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER, gripper_centre
from .scene import Scene

__all__ = ["TaskState", "UR5GraspEnv"]

#: Candidate layouts per rejection-sampling draw and the number of draws before giving up.
_BATCH = 32
_MAX_SAMPLING_DRAWS = 1000


@dataclass(frozen=True)
class TaskState:
    """Task-level ground truth (what a real cell would know from its setup).

    Attributes:
        target: target position (cube centre resting on the target), base_link, (3,).
        obstacles: obstacle box centres, (0, 3) without obstacles, else (2, 3).
        grasped: both fingers hold the cube.
        collision: the last control step had an arm/gripper contact with table/obstacle.
        success: the cube centre is within ``success_tolerance`` of the target.
        released: the cube was released at the target during this episode.
        steps: control steps since reset.
    """

    target: NDArray[np.float64]
    obstacles: NDArray[np.float64]
    grasped: bool
    collision: bool
    success: bool
    released: bool
    steps: int


class UR5GraspEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """UR5 + RG2-like gripper picking a 4 cm ArUco cube and placing it on a target.

    Args:
        config: ``EnvConfig`` (None: defaults), or a path to a YAML file for
            ``load_env_config``.
        obstacles: the obstacle-avoidance task (two box obstacles, 21-D state).
        render_mode: None or ``"rgb_array"`` (``render()`` returns the camera's RGB image).

    Observation (float32, bounds from ``task.observation_bounds``): joint angles (6),
    gripper centre (3), cube centre (3), target (3)[, obstacle 1 (3), obstacle 2 (3)], all in
    base_link. Action: 6 joint increments in [-1, 1] (values outside are clipped), scaled by
    ``config.max_joint_step``.

    ``reset(options=...)`` accepts ``{"object": xy|xyz, "target": xy|xyz, "obstacles":
    [[x, y], [x, y]]}`` to pin positions instead of sampling them.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 24}

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | str | Path | None = None,
        obstacles: bool = False,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if config is None:
            config = EnvConfig()
        elif isinstance(config, (str, Path)):
            config = load_env_config(config)
        elif isinstance(config, Mapping):  # e.g. gymnasium.make(id, config={...}) from a YAML
            config = EnvConfig.from_dict(dict(config))
        elif not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, a mapping of its fields, a YAML path or None, "
                            f"got {type(config).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = config
        self.obstacles = bool(obstacles)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / config.control_period))}
        self._obs_low, self._obs_high = task.observation_bounds(config, self.obstacles)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self._scene = Scene(config, self.obstacles)
        self._home = np.asarray(config.home_q, dtype=np.float64)
        self._target = np.zeros(3)
        self._obstacle_centres = np.zeros((2 if self.obstacles else 0, 3))
        self._steps = 0
        self._started = False
        self._closed = False
        self._armed = True
        self._grasped = False
        self._last_distances = (0.0, 0.0)
        self._released = False
        self._held = task.HeldObject()  # observe_held_object: the cell's estimate
        self._collision = False
        self._obstacle_collision = False
        self._success = False
        self._extra_physics = False
        self._pending_collision = False  # a contact while command_gripper ran physics
        self._grasped_at_step = False  # `grasped` at the end of the last control step
        self._episode_physics: Any = None  # randomization.EpisodePhysics of the next resets
        self._latency_substeps = 0  # physics substeps a command arrives late (randomisation)
        self._tail: list[list[float]] = []  # the previous command's targets still to run
        self._last_target = self._home.copy()
        self._last_action = np.zeros(6)  # the previous increment (observe_last_action)

    # ======================================================================================
    # gymnasium API
    # ======================================================================================
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode: arm at ``home_q``, gripper open, cube/target/obstacles sampled
        with ``self.np_random`` (deterministic for a given ``seed``)."""
        super().reset(seed=seed)
        obj, target, obstacles = self._sample_layout(options or {})
        sc = self._scene
        physics = self._episode_physics
        if physics is not None:  # domain randomisation: the bodies rest on the shifted table
            dz = physics.table_height_offset
            obj = obj + [0.0, 0.0, dz + 0.5 * (physics.object_size - self.cfg.object_size)]
            target = target + [0.0, 0.0, dz + 0.5 * (physics.object_size - self.cfg.object_size)]
            obstacles = obstacles + [0.0, 0.0, dz]
        sc.reset_world(self._home, obj, target, obstacles, physics)
        self._latency_substeps = 0 if physics is None else int(physics.latency_substeps)
        self._tail = [self._home.tolist()] * self._latency_substeps  # nothing commanded yet: hold
        self._last_target = self._home.copy()
        self._last_action = np.zeros(6)
        self._target = target
        self._obstacle_centres = obstacles
        self._steps = 0
        self._started = True
        self._closed = False
        self._armed = True
        self._grasped = False
        self._released = False
        self._held.reset()
        self._collision = False
        self._obstacle_collision = False
        self._pending_collision = False
        self._grasped_at_step = False
        q = sc.joint_positions()
        g = gripper_centre(q)
        b, _ = sc.cube_pose()
        d_bg, d_by = task.distances(b, g, self._target)
        self._success = task.success_from_distance(d_by, self.cfg)
        self._last_distances = (d_bg, d_by)
        return self._observation(q, g, b), self._info(d_bg, d_by)

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply joint increments ``action * max_joint_step`` (see the module docstring).

        Raises:
            ValueError: the action is not 6 finite numbers (the message names the problem).
            RuntimeError: ``reset()`` was never called.
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,), got shape {a.shape}")
        if not np.all(np.isfinite(a)):  # not the sum: finite values may overflow it (1e308 * 6)
            raise ValueError(f"action contains NaN or inf: {a.tolist()}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        q = self._scene.joint_positions()
        if self.cfg.action_reference == "setpoint":  # on the previous command's target
            return self._control_step(self._last_target + a * self.cfg.max_joint_step, q, self._last_target)
        return self._control_step(q + a * self.cfg.max_joint_step, q)

    def set_episode_physics(self, physics: Any) -> None:
        """Cube mass, friction, size and table height offset of the following episodes (a
        :class:`~.randomization.EpisodePhysics`; None: the config's). Takes effect at the
        next ``reset``; :class:`~.randomization.RandomizedEnv` draws one per episode."""
        self._episode_physics = physics

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """RGB image of the simulated D435i for ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_rgbd().rgb

    def close(self) -> None:
        scene = getattr(self, "_scene", None)
        if scene is not None:
            scene.close()
            self._scene = None  # type: ignore[assignment]
        super().close()

    # ======================================================================================
    # ROS bridge / lock-step API
    # ======================================================================================
    def set_joint_targets(
        self, q_abs: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One control step towards an *absolute* joint target (alternative to ``step``).

        ``q_abs`` (6 joint angles [rad], UR driver order ``JOINT_NAMES``) is clamped to the
        joint limits and then to ``max_joint_step`` around the current joint positions (with
        ``action_reference: setpoint``: around the previous target, and to twice that around
        the joint positions, as ``step()``); the step then runs exactly like ``step()``
        (physics, grasp state, collision, reward).
        Use it to execute ``/forward_position_controller/commands`` in lock-step.

        Returns:
            ``(obs, reward, terminated, truncated, info)`` as ``step()``.

        Raises:
            ValueError: ``q_abs`` is not 6 finite numbers.
            RuntimeError: ``reset()`` was never called.
        """
        q_t = np.asarray(q_abs, dtype=np.float64)
        if q_t.shape != (6,):
            raise ValueError(f"joint target must have shape (6,), got shape {q_t.shape}")
        if not np.all(np.isfinite(q_t)):  # not the sum: finite values may overflow it (1e308 * 6)
            raise ValueError(f"joint target contains NaN or inf: {q_t.tolist()}")
        ref = self._last_target if self.cfg.action_reference == "setpoint" else None
        return self._control_step(q_t, self._scene.joint_positions(), ref)

    def joint_positions(self) -> NDArray[np.float64]:
        """Measured joint angles [rad], shape (6,), order ``JOINT_NAMES``."""
        return self._scene.joint_positions()

    def joint_setpoint(self) -> NDArray[np.float64]:
        """The previous control step's target [rad] (``home_q`` after a reset): the set-point
        the arm's controller moves to, ahead of the measured joints under a latency."""
        return self._last_target.copy()

    def joint_velocities(self) -> NDArray[np.float64]:
        """Measured joint velocities [rad/s], shape (6,), order ``JOINT_NAMES``."""
        return self._scene.joint_velocities()

    @property
    def joint_names(self) -> tuple[str, ...]:
        """UR driver joint names, the order of all joint vectors."""
        return JOINT_NAMES

    @property
    def control_period(self) -> float:
        """Simulated duration of one control step [s] (``substeps * physics_time_step``)."""
        return self.cfg.control_period

    def gripper_opening(self) -> float:
        """Distance between the finger pads [m] (0.085 open, ~object_size when holding)."""
        return self._scene.gripper_opening()

    def finger_positions(self) -> dict[str, float]:
        """Measured positions [m] of the two finger joints of the URDF, by joint name
        (``rg2_left_finger_joint``, ``rg2_right_finger_joint``: half openings, they sum to
        :meth:`gripper_opening`)."""
        left, right = self._scene.finger_positions()
        return {"rg2_left_finger_joint": left, "rg2_right_finger_joint": right}

    def gripper_centre(self) -> NDArray[np.float64]:
        """Gripper centre ``g`` in base_link from the measured joints (same as the obs)."""
        return gripper_centre(self._scene.joint_positions())

    @property
    def gripper_closed(self) -> bool:
        """The gripper is commanded closed (by the automatic grasp or ``command_gripper``)."""
        return self._closed

    def command_gripper(self, close: bool) -> bool:
        """Close or open the gripper now; only with ``EnvConfig.gripper_control: "external"``.

        The same physics as the automatic grasp and release (the module docstring, step 3):
        closing drives the fingers shut for ``grasp_substeps`` physics steps with the arm held;
        the cube then counts as ``grasped`` while both fingers touch it, so closing with the
        gripper centre within ``grasp_radius`` of the cube grasps it (by friction) and closing
        elsewhere closes on nothing. The gripper stays closed until commanded open, also when
        the cube slips out. Opening holds the arm ``settle_substeps`` steps, then opens for
        ``release_substeps``; a held cube let go within ``success_tolerance`` of the target
        counts as ``released``. Commanding the state the gripper is in does nothing.

        No control step is taken (``steps``, the observation's time and the reward are those
        of the last step); a contact during these physics steps counts as a collision of the
        next control step. ``grasped`` and ``success`` of :meth:`task_state` are updated.

        Returns:
            whether the cube is grasped afterwards.

        Raises:
            RuntimeError: ``gripper_control`` is "auto" (the env drives the gripper itself), or
                ``reset()`` was never called.
        """
        cfg = self.cfg
        if cfg.gripper_control != "external":
            raise RuntimeError('command_gripper needs EnvConfig.gripper_control "external" (it is "auto": '
                               "the env closes and opens the gripper by itself)")
        if not self._started:
            raise RuntimeError("call reset() before command_gripper()")
        sc = self._scene
        if close and not self._closed:
            sc.set_gripper_open(False)
            self._pending_collision = self._hold(cfg.grasp_substeps) or self._pending_collision
            self._closed = True
        elif not close and self._closed:
            self._pending_collision = self._hold(cfg.settle_substeps) or self._pending_collision
            held = all(sc.finger_contacts())
            b, _ = sc.cube_pose()
            at_target = float(np.linalg.norm(b - self._target)) <= cfg.success_tolerance
            sc.set_gripper_open(True)
            self._pending_collision = self._hold(cfg.release_substeps) or self._pending_collision
            self._closed = False
            self._released = self._released or (held and at_target)
        self._grasped = self._closed and all(sc.finger_contacts())
        b, _ = sc.cube_pose()
        self._success = task.success_from_distance(float(np.linalg.norm(b - self._target)), cfg)
        return self._grasped

    def task_state(self) -> TaskState:
        """Target, obstacles and the grasp/collision/success flags of the last step."""
        return TaskState(
            target=self._target.copy(),
            obstacles=self._obstacle_centres.copy(),
            grasped=self._grasped,
            collision=self._collision,
            success=self._success,
            released=self._released,
            steps=self._steps,
        )

    # ======================================================================================
    # ground truth for perception
    # ======================================================================================
    def object_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Cube centre (3,) and orientation quaternion xyzw (4,) in base_link."""
        return self._scene.cube_pose()

    def object_marker_pose(self) -> NDArray[np.float64]:
        """4x4 pose of the cube's top-face ArUco marker (OpenCV marker frame) in base_link."""
        pos, quat = self._scene.cube_pose()
        t = np.eye(4)
        t[:3, :3] = np.asarray(self._scene.client.getMatrixFromQuaternion(quat)).reshape(3, 3)
        t[:3, 3] = pos + t[:3, 2] * 0.5 * self.cfg.object_size
        return t

    def calibration_marker_pose(self) -> NDArray[np.float64]:
        """4x4 pose of the fixed calibration marker in base_link: origin at the marker
        centre on its face, x/y as the OpenCV marker frame (x right, y up in the marker
        image), z out of the table."""
        return self._scene.calib_pose.copy()

    def camera_pose(self) -> NDArray[np.float64]:
        """4x4 pose of the camera's optical frame (x right, y down, z forward) in base_link, as
        configured (believed); an episode's camera pose error (domain randomisation) moves
        only the camera the frames are rendered from (``RGBDFrame.T_base_camera``)."""
        return self._scene.T_base_camera.copy()

    def camera_intrinsics(self) -> NDArray[np.float64]:
        """3x3 intrinsics at the configured resolution."""
        return self._scene.camera_intrinsics()

    def render_rgbd(self, width: int | None = None, height: int | None = None) -> RGBDFrame:
        """Render one aligned RGB-D frame now (the only place rendering happens unless
        ``render_in_step``); ``width``/``height`` override the configured resolution."""
        return self._scene.render(width, height)

    # ======================================================================================
    # internals
    # ======================================================================================
    def _control_step(
        self, q_target: NDArray[np.float64], q0: NDArray[np.float64], ref: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Move from the measured joints ``q0`` towards ``q_target`` (clamped to the joint
        limits and to ``max_joint_step`` around ``ref``, default ``q0``; with a ``ref``, also
        to twice that around ``q0``), then update grasp, collision, reward."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        cfg = self.cfg
        sc = self._scene
        was_grasped = self._grasped_at_step  # = self._grasped unless command_gripper ran since
        step = cfg.max_joint_step
        q_t = np.minimum(np.maximum(q_target, JOINT_LOWER), JOINT_UPPER)
        base = q0 if ref is None else ref
        q_t = np.minimum(np.maximum(q_t, base - step), base + step)
        if ref is not None:  # EnvConfig.action_reference "setpoint": no wind-up past the measured arm
            q_t = np.minimum(np.maximum(q_t, q0 - 2 * step), q0 + 2 * step)
        self._last_action = (q_t - base) / step  # the increment executed, in action units
        collision, obstacle_hit = self._pending_collision, False
        self._pending_collision = False
        n = cfg.substeps
        command, physics_step, check = sc.command_arm, sc.step, sc.robot_collision
        k = self._latency_substeps
        if k == 0:
            # Straight joint-space line from q0 to q_t, one target per physics step.
            targets = (q0 + np.outer(np.arange(1, n + 1) / n, q_t - q0)).tolist()
        else:
            # Actuation latency (domain randomisation): the command reaches the controller k
            # physics steps after the state it answers was measured. Until then the previous
            # command's line runs on; the new line starts from the previous target (as a
            # joint trajectory controller starts from its last set-point) and still lasts a
            # whole control period, so its last k targets run in the next step: the state
            # the policy sees next lags its command.
            seg = (self._last_target + np.outer(np.arange(1, n + 1) / n, q_t - self._last_target)).tolist()
            targets = self._tail + seg[: n - k]
            self._tail = seg[n - k:]
        self._last_target = q_t
        for target in targets:
            command(target)
            physics_step()
            if check():
                collision = True
                obstacle_hit = obstacle_hit or (self.obstacles and sc.obstacle_contact())
        q = sc.joint_positions()
        g = gripper_centre(q)
        b, _ = sc.cube_pose()
        b_before_close = b  # the cube's last position a camera saw before the fingers closed
        if self._update_grasp(g, b):
            collision = True
        if self._extra_physics:
            q = sc.joint_positions()
            g = gripper_centre(q)
            b, _ = sc.cube_pose()

        self._steps += 1
        self._collision = collision
        self._obstacle_collision = bool(obstacle_hit)
        d_bg, d_by = task.distances(b, g, self._target)
        self._success = task.success_from_distance(d_by, cfg)
        penalised = task.penalised_collision(collision, self.obstacles, cfg)
        if cfg.reward_mode == "progress":
            d_bg0, d_by0 = self._last_distances
            r = task.progress_reward(d_bg0, d_by0, d_bg, d_by, self._grasped and not was_grasped, self._success,
                                     penalised, cfg)
        else:
            r = task.reward_from_distances(d_bg, d_by, penalised, cfg)
        self._last_distances = (d_bg, d_by)
        self._grasped_at_step = self._grasped
        terminated = (collision and cfg.terminate_on_collision) or (
            self._success and cfg.terminate_on_success
        )
        truncated = self._steps >= cfg.max_episode_steps
        info = self._info(d_bg, d_by)
        if cfg.render_in_step:
            info["rgbd"] = self.render_rgbd()
        b_seen = b
        if cfg.observe_held_object:  # what a cell estimates while the marker is hidden
            b_seen = self._held.position(self._grasped, g, b_before_close if self._grasped else b,
                                         fresh=not self._grasped)
        return self._observation(q, g, b_seen), r, bool(terminated), bool(truncated), info

    def _hold(self, n: int) -> bool:
        """Run ``n`` physics steps with the current motor targets; True on collision."""
        sc = self._scene
        collision = False
        for _ in range(n):
            sc.step()
            collision = sc.robot_collision() or collision
        return collision

    def _update_grasp(self, g: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Grasp state machine after the arm motion (``g``, ``b``: gripper centre and cube
        now). Sets ``_extra_physics`` if it ran physics steps; returns True on collision.
        With ``gripper_control: "external"`` it only reads whether the fingers hold the cube."""
        cfg = self.cfg
        sc = self._scene
        collision = False
        self._extra_physics = False
        if cfg.gripper_control == "external":
            self._grasped = self._closed and all(sc.finger_contacts())
            return False
        d_bg = float(np.linalg.norm(b - g))
        if not self._closed:
            if not self._armed and d_bg > cfg.grasp_radius:
                self._armed = True
            if self._armed and not self._released and d_bg <= cfg.grasp_radius:
                sc.set_gripper_open(False)
                collision = self._hold(cfg.grasp_substeps) or collision
                self._extra_physics = True
                self._closed = True
        if self._closed:
            left, right = sc.finger_contacts()
            if not (left and right):
                sc.set_gripper_open(True)
                self._closed = False
                self._armed = False
                self._grasped = False
            else:
                self._grasped = True
                b, _ = sc.cube_pose()
                if float(np.linalg.norm(b - self._target)) <= cfg.success_tolerance:
                    # Stop the arm (and the cube with it), then open.
                    collision = self._hold(cfg.settle_substeps) or collision
                    sc.set_gripper_open(True)
                    collision = self._hold(cfg.release_substeps) or collision
                    self._extra_physics = True
                    self._closed = False
                    self._grasped = False
                    self._released = True
        return collision

    def _observation(
        self, q: NDArray[np.float64], g: NDArray[np.float64], b: NDArray[np.float64]
    ) -> NDArray[np.float32]:
        """The state from the measured joints ``q``, gripper centre ``g`` and cube ``b``."""
        q, g = task.state_arm(self.cfg, q, g, self._last_target)
        return task.build_observation(
            q, g, b, self._target, self._obstacle_centres if self.obstacles else None,
            low=self._obs_low, high=self._obs_high, last_action=self.last_action(),
        )

    def last_action(self) -> NDArray[np.float64] | None:
        """The previous control step's increment in action units (``(q_target - q) /
        max_joint_step``, zero after a reset) when ``EnvConfig.observe_last_action``, else None."""
        return self._last_action.copy() if self.cfg.observe_last_action else None

    def _info(self, d_bg: float, d_by: float) -> dict[str, Any]:
        return {
            "dist_object_gripper": d_bg,
            "dist_object_target": d_by,
            "grasped": self._grasped,
            "success": self._success,
            "is_success": self._success,
            "collision": self._collision,
            "obstacle_collision": self._obstacle_collision,
            "released": self._released,
            "steps": self._steps,
        }

    # --- layout sampling -------------------------------------------------------------------
    def _sample_layout(
        self, options: dict[str, Any]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Cube, target and obstacle centres, drawn from ``self.np_random``.

        Rejection sampling in batches of ``_BATCH`` candidate layouts per draw (one numpy
        call per quantity instead of one per candidate); the first valid candidate wins, so
        the layout is a deterministic function of the generator state.
        """
        unknown = set(options) - {"object", "target", "obstacles"}
        if unknown:
            raise ValueError(f"unknown reset option(s): {sorted(unknown)}")
        cfg = self.cfg
        rng = self.np_random
        z_obj = cfg.target_z
        z_obs = cfg.table_top_z + 0.5 * cfg.obstacle_size[2]

        def xy_option(key: str) -> NDArray[np.float64] | None:
            if options.get(key) is None:
                return None
            v = np.asarray(options[key], dtype=np.float64).reshape(-1)
            if v.shape not in ((2,), (3,)) or not np.all(np.isfinite(v)):
                raise ValueError(f"reset option {key!r} must be 2 or 3 finite numbers")
            return v[:2]

        def draw(region: tuple[tuple[float, float], tuple[float, float]],
                 fixed: NDArray[np.float64] | None) -> NDArray[np.float64]:
            if fixed is not None:
                return np.broadcast_to(fixed, (_BATCH, 2))
            (x0, x1), (y0, y1) = region
            return rng.uniform((x0, y0), (x1, y1), size=(_BATCH, 2))

        fixed_obj = xy_option("object")
        fixed_target = xy_option("target")
        fixed_obstacles = None
        if self.obstacles and options.get("obstacles") is not None:
            arr = np.asarray(options["obstacles"], dtype=np.float64)
            if arr.shape not in ((2, 2), (2, 3)) or not np.all(np.isfinite(arr)):
                raise ValueError("reset option 'obstacles' must be 2 points of 2 or 3 numbers")
            fixed_obstacles = arr[:, :2]
        both_fixed = fixed_obj is not None and fixed_target is not None
        min_dist = (cfg.obstacle_min_object_target_distance if self.obstacles
                    else cfg.min_object_target_distance)

        for _ in range(_MAX_SAMPLING_DRAWS):
            obj = draw(cfg.object_region, fixed_obj)
            target = draw(cfg.target_region, fixed_target)
            ok = np.ones(_BATCH, dtype=bool)
            if not both_fixed:
                ok &= np.linalg.norm(obj - target, axis=1) >= min_dist
            obstacles = np.zeros((_BATCH, 0, 2))
            if self.obstacles:
                if fixed_obstacles is not None:
                    obstacles = np.broadcast_to(fixed_obstacles, (_BATCH, 2, 2))
                else:
                    obstacles, valid = self._draw_obstacles(obj, target)
                    ok &= valid
            if ok.any():
                i = int(np.argmax(ok))
                return (
                    np.array([obj[i, 0], obj[i, 1], z_obj]),
                    np.array([target[i, 0], target[i, 1], z_obj]),
                    np.column_stack([obstacles[i], np.full(obstacles.shape[1], z_obs)]),
                )
        if both_fixed:
            raise ValueError("reset options: no obstacle layout keeps obstacle_clearance from "
                             "the given object and target (pass 'obstacles' too)")
        raise RuntimeError("could not sample a task layout; the regions are too small for the distances")

    def _draw_obstacles(
        self, obj: NDArray[np.float64], target: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Candidate obstacle pairs for candidate (cube, target) pairs, shapes (B, 2, 2), (B,).

        Obstacle 1 stands on the cube-target segment (at a fraction 0.5 +- 0.05, shifted
        sideways by up to ``obstacle_jitter``), obstacle 2 anywhere in the obstacle region;
        a candidate is valid when both lie in the region and keep ``obstacle_clearance``
        from the cube, the target and each other.
        """
        cfg = self.cfg
        rng = self.np_random
        (x0, x1), (y0, y1) = cfg.obstacle_region
        n = obj.shape[0]
        seg = target - obj
        length = np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
        normal = np.column_stack([-seg[:, 1], seg[:, 0]]) / length
        frac = rng.uniform(0.45, 0.55, size=(n, 1))
        side = rng.uniform(-1.0, 1.0, size=(n, 1)) * cfg.obstacle_jitter
        o1 = obj + frac * seg + side * normal
        o2 = rng.uniform((x0, y0), (x1, y1), size=(n, 2))

        def clear(o: NDArray[np.float64]) -> NDArray[np.bool_]:
            inside = (o[:, 0] >= x0) & (o[:, 0] <= x1) & (o[:, 1] >= y0) & (o[:, 1] <= y1)
            d = np.minimum(np.linalg.norm(o - obj, axis=1), np.linalg.norm(o - target, axis=1))
            return inside & (d >= cfg.obstacle_clearance)

        valid = clear(o1) & clear(o2) & (np.linalg.norm(o1 - o2, axis=1) >= cfg.obstacle_clearance)
        return np.stack([o1, o2], axis=1), valid
