"""Task definition shared by the simulator, the trainer and the ROS policy node (no pybullet).

Section 4.2 of Lan et al. (2023):

* state ``s = [theta (6), g (3), b (3), y (3)]`` (15-D), plus ``o1 (3), o2 (3)`` with
  obstacles (21-D): joint angles, gripper centre, object, target, obstacle centres;
* reward Eq. (26) ``e1 / d(b, g) + e2 / d(b, y)``, Eq. (27) the same ``- e3`` on collision
  in the obstacle task (``penalised_collision``), distances truncated below at
  ``min_distance``.

The functions take plain arrays and a parameter object with the named attributes (an
``EnvConfig`` has them all), so the ROS side reuses exactly this code.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kinematics import (
    DH_A,
    DH_D,
    FINGERTIP_BELOW_CENTRE,
    GRIPPER_HALF_XY_HOLDING,
    GRIPPER_HALF_XY_OPEN,
    JOINT_LOWER,
    JOINT_UPPER,
    TCP_OFFSET,
    gripper_centre,
    gripper_centre_torch,
)

__all__ = [
    "CameraGripper",
    "HeldObject",
    "marker_visible",
    "predicted_gripper_offsets",
    "progress_reward",
    "OBS_DIM",
    "OBS_DIM_OBSTACLES",
    "REACH",
    "BoundsParams",
    "RewardParams",
    "SuccessParams",
    "build_observation",
    "state_arm",
    "distances",
    "is_success",
    "observation_bounds",
    "penalised_collision",
    "reward",
    "reward_bounds",
    "reward_from_distances",
    "success_from_distance",
]

#: Observation sizes of the two tasks.
OBS_DIM = 15
OBS_DIM_OBSTACLES = 21


class RewardParams(Protocol):
    """Attributes ``reward`` reads (satisfied by ``EnvConfig``)."""

    @property
    def e1(self) -> float: ...
    @property
    def e2(self) -> float: ...
    @property
    def e3(self) -> float: ...
    @property
    def min_distance(self) -> float: ...


class SuccessParams(Protocol):
    """Attributes ``is_success`` reads (satisfied by ``EnvConfig``)."""

    @property
    def success_tolerance(self) -> float: ...


def _all_finite(arr: NDArray[np.float64]) -> bool:
    # NaN and +-inf propagate through the sum (inf - inf = NaN); cheaper than isfinite().all().
    return math.isfinite(float(arr.sum()))


def _vec3(name: str, v: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not _all_finite(arr):
        raise ValueError(f"{name} contains NaN or inf: {arr}")
    return arr


def _norm3(v: NDArray[np.float64]) -> float:
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


def distances(object_pos: ArrayLike, gripper_pos: ArrayLike, target_pos: ArrayLike) -> tuple[float, float]:
    """Euclidean distances ``(d(b, g), d(b, y))`` (not truncated)."""
    b = _vec3("object_pos", object_pos)
    g = _vec3("gripper_pos", gripper_pos)
    y = _vec3("target_pos", target_pos)
    return _norm3(b - g), _norm3(b - y)


class PenaltyParams(Protocol):
    """Attributes ``penalised_collision`` reads (satisfied by ``EnvConfig``)."""

    @property
    def e3_without_obstacles(self) -> bool: ...


def penalised_collision(collision: bool, obstacles: bool, cfg: PenaltyParams) -> bool:
    """Whether ``e3`` applies to this step: a collision in the obstacle task (Eq. (27)), or
    in the task without obstacles only with ``cfg.e3_without_obstacles`` (Eq. (26) has no
    penalty term; the contact still ends the episode)."""
    return bool(collision and (obstacles or cfg.e3_without_obstacles))


def reward_from_distances(d_bg: float, d_by: float, collision: bool, cfg: RewardParams) -> float:
    """Eq. (26)/(27) from the two distances (``reward`` = this after ``distances``)."""
    r = cfg.e1 / max(d_bg, cfg.min_distance) + cfg.e2 / max(d_by, cfg.min_distance)
    if collision:
        r -= cfg.e3
    return float(r)


def progress_reward(d_bg0: float, d_by0: float, d_bg: float, d_by: float, grasped_now: bool, success: bool,
                    collision: bool, cfg: Any) -> float:
    """``reward_mode: progress`` (``EnvConfig``; not the paper): potential-based progress
    ``progress_scale * (Phi(s') - Phi(s))``, ``Phi = -(d(b,g) + d(b,y))``, plus
    ``grasp_bonus`` on the step of the grasp and ``place_bonus`` while the cube is at the
    target, minus ``e3`` on a penalised collision. ``(d_bg0, d_by0)``: before the step."""
    r = cfg.progress_scale * ((d_bg0 + d_by0) - (d_bg + d_by))
    r += cfg.grasp_bonus * float(grasped_now) + cfg.place_bonus * float(success)
    if collision:
        r -= cfg.e3
    return float(r)


def reward_bounds(cfg: RewardParams) -> tuple[float, float]:
    """Every reward the configured mode can pay. Eq. (26)/(27): ``[-e3, (e1 + e2) /
    min_distance]`` (both 1/d terms are truncated at ``min_distance``; the collision penalty
    is the only negative part). Progress mode: a step changes each distance by at most the
    reach diameter, so ``+-2 * 2 REACH * progress_scale`` plus the bonuses / the penalty."""
    extra: Any = cfg  # the progress fields are EnvConfig's (not part of RewardParams)
    if getattr(extra, "reward_mode", "paper") == "progress":
        span = 4.0 * REACH * float(extra.progress_scale)
        high = span + float(extra.grasp_bonus) + float(extra.place_bonus)
        return float(-span - max(cfg.e3, 0.0)), float(high)
    high = (cfg.e1 + cfg.e2) / cfg.min_distance
    return float(-max(cfg.e3, 0.0)), float(high)


def reward(
    object_pos: ArrayLike,
    gripper_pos: ArrayLike,
    target_pos: ArrayLike,
    collision: bool,
    cfg: RewardParams,
) -> float:
    """Reward of Eq. (26) ``e1/d(b,g) + e2/d(b,y)``, minus ``e3`` on collision (Eq. (27)).

    Both distances are truncated below at ``cfg.min_distance`` (Section 4.2: "we truncated
    the distance to a reasonable limit"). ``collision`` is whether the step is *penalised*:
    pass ``penalised_collision(contact, obstacles, cfg)``, which is false in the task without
    obstacles by default (pure Eq. (26)).
    """
    d_bg, d_by = distances(object_pos, gripper_pos, target_pos)
    return reward_from_distances(d_bg, d_by, collision, cfg)


def success_from_distance(d_by: float, cfg: SuccessParams) -> bool:
    """``is_success`` from the cube-target distance."""
    return bool(d_by <= cfg.success_tolerance)


def is_success(object_pos: ArrayLike, target_pos: ArrayLike, cfg: SuccessParams) -> bool:
    """Success: the cube centre lies within ``cfg.success_tolerance`` of the target."""
    b = _vec3("object_pos", object_pos)
    y = _vec3("target_pos", target_pos)
    return success_from_distance(_norm3(b - y), cfg)


class StateArmParams(Protocol):
    """Attributes ``state_arm`` reads (satisfied by ``EnvConfig``)."""

    @property
    def observe_setpoint(self) -> bool: ...
    @property
    def observe_measured_gripper(self) -> bool: ...


def state_arm(
    cfg: StateArmParams, joints: NDArray[np.float64], gripper: NDArray[np.float64],
    setpoint: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The joints and gripper centre the state shows (issue 17): the measured ``joints`` and
    ``gripper`` (their forward kinematics, or the TCP pose a node reads), or with
    ``cfg.observe_setpoint`` the previous command's ``setpoint`` and its forward kinematics
    (the measured ``gripper`` with ``cfg.observe_measured_gripper``). ``setpoint`` None (no
    command yet on a node): the measured ones. The env, ``RandomizedEnv`` and
    ``policy_node`` all build the state's arm here."""
    if not cfg.observe_setpoint or setpoint is None:
        return joints, gripper
    return setpoint, gripper if cfg.observe_measured_gripper else gripper_centre(setpoint)


def build_observation(
    joints: ArrayLike,
    gripper: ArrayLike,
    obj: ArrayLike,
    target: ArrayLike,
    obstacles: ArrayLike | None = None,
    *,
    low: ArrayLike | None = None,
    high: ArrayLike | None = None,
    last_action: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """State vector of Section 4.2: ``[theta, g, b, y]`` or ``[theta, g, b, y, o1, o2]``, with
    ``last_action`` (``EnvConfig.observe_last_action``) the 6 previous increments appended.

    Args:
        joints: 6 joint angles [rad] in UR driver order (shoulder_pan ... wrist_3).
        gripper: gripper centre in base_link (``kinematics.gripper_centre(joints)``).
        obj: cube centre in base_link.
        target: target position (cube centre at rest on the target) in base_link.
        obstacles: None or an empty array for the 15-D task, else shape (2, 3) (or (6,)):
            obstacle centres in base_link.
        low, high: optional bounds (``observation_bounds``); the result is clipped to them.

    Returns:
        float32 array of shape (15,) or (21,).

    Raises:
        ValueError: wrong shapes or non-finite values (message names the argument).
    """
    q = np.asarray(joints, dtype=np.float64)
    if q.shape != (6,):
        raise ValueError(f"joints must have shape (6,), got {q.shape}")
    if not _all_finite(q):
        raise ValueError(f"joints contains NaN or inf: {q}")
    parts = [q, _vec3("gripper", gripper), _vec3("obj", obj), _vec3("target", target)]
    if obstacles is not None:
        o = np.asarray(obstacles, dtype=np.float64)
        if o.size:
            if o.size != 6:
                raise ValueError(f"obstacles must hold 2 points of 3 coordinates, got shape {o.shape}")
            if not _all_finite(o):
                raise ValueError(f"obstacles contains NaN or inf: {o}")
            parts.append(o.reshape(6))
    if last_action is not None:
        a = np.asarray(last_action, dtype=np.float64)
        if a.shape != (6,) or not _all_finite(a):
            raise ValueError(f"last_action must be 6 finite numbers, got {a.tolist()}")
        parts.append(np.clip(a, -1.0, 1.0))
    obs = np.concatenate(parts)
    if low is not None:
        obs = np.maximum(obs, np.asarray(low, dtype=np.float64))
    if high is not None:
        obs = np.minimum(obs, np.asarray(high, dtype=np.float64))
    return obs.astype(np.float32)


class BoundsParams(Protocol):
    """Attributes ``observation_bounds`` reads (satisfied by ``EnvConfig``)."""

    @property
    def home_q(self) -> tuple[float, ...]: ...
    @property
    def max_joint_step(self) -> float: ...
    @property
    def max_episode_steps(self) -> int: ...
    @property
    def table_top_z(self) -> float: ...
    @property
    def table_half_extent(self) -> float: ...
    @property
    def object_size(self) -> float: ...
    @property
    def target_region(self) -> tuple[tuple[float, float], tuple[float, float]]: ...
    @property
    def obstacle_region(self) -> tuple[tuple[float, float], tuple[float, float]]: ...
    @property
    def obstacle_size(self) -> tuple[float, float, float]: ...
    @property
    def observe_last_action(self) -> bool: ...


#: Upper bound of the distance from the shoulder centre to the gripper centre:
#: |a2| + |a3| + sqrt(d5^2 + (d4 + d6 + tcp)^2) (triangle inequality over the wrist chain;
#: the sampled maximum is 1.092 m).
REACH = float(abs(DH_A[1]) + abs(DH_A[2]) + np.hypot(DH_D[4], DH_D[3] + DH_D[5] + TCP_OFFSET))
#: Margin for the few millimetres the solver lets a link sink into the table.
_PENETRATION = 0.05
#: Half-width of the bounds of coordinates that are constant (target/obstacle z).
_FLAT = 0.02


def observation_bounds(cfg: BoundsParams, obstacles: bool) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Finite bounds ``(low, high)`` of the observation, as tight as the task allows.

    * joints: ``home_q +- max_episode_steps * max_joint_step`` (all an episode can reach),
      intersected with the joint limits;
    * gripper: the arm's reach sphere around the shoulder (``REACH``) cut at the table top
      (minus a small penetration margin);
    * object: the same box (the cube lies on the table or in the gripper);
    * target: the target region, z = resting height +- 2 cm;
    * obstacles: the obstacle region, z = box-centre height +- 2 cm.

    Out-of-box values (only a cube knocked off the table could produce them) are clipped by
    ``build_observation(..., low=, high=)``.
    """
    home = np.asarray(cfg.home_q, dtype=np.float64)
    span = cfg.max_episode_steps * cfg.max_joint_step
    q_lo = np.maximum(home - span, JOINT_LOWER)
    q_hi = np.minimum(home + span, JOINT_UPPER)
    shoulder_z = float(DH_D[0])
    reach_xy = min(REACH, cfg.table_half_extent)
    pos_lo = np.array([-reach_xy, -reach_xy, cfg.table_top_z - _PENETRATION])
    pos_hi = np.array([reach_xy, reach_xy, shoulder_z + REACH])
    z_t = cfg.table_top_z + 0.5 * cfg.object_size
    (tx0, tx1), (ty0, ty1) = cfg.target_region
    t_lo = np.array([tx0, ty0, z_t - _FLAT])
    t_hi = np.array([tx1, ty1, z_t + _FLAT])
    low = [q_lo, pos_lo, pos_lo, t_lo]
    high = [q_hi, pos_hi, pos_hi, t_hi]
    if obstacles:
        (ox0, ox1), (oy0, oy1) = cfg.obstacle_region
        z_o = cfg.table_top_z + 0.5 * cfg.obstacle_size[2]
        o_lo = np.array([ox0, oy0, z_o - _FLAT])
        o_hi = np.array([ox1, oy1, z_o + _FLAT])
        low += [o_lo, o_lo]
        high += [o_hi, o_hi]
    if cfg.observe_last_action:  # the previous increment, in action units
        low.append(-np.ones(6))
        high.append(np.ones(6))
    return np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32)


#: Joint increment of a full action (``EnvConfig.max_joint_step`` default) [rad].
_MAX_JOINT_STEP = 0.12


def predicted_gripper_offsets(obs: Any, action: Any, max_joint_step: float = _MAX_JOINT_STEP) -> Any:
    """Kernel input map for ``klsac_core`` (``kernel.input_map:
    ur5_sim_bridge.envs.task:predicted_gripper_offsets``): where the commanded increment
    takes the gripper, relative to the cube and to the target,
    ``[g(theta + a dq) - b, g(theta + a dq) - y]`` [m], shape ``(B, 6)``.

    ``obs`` is a batch of states ``[theta, g, b, y, ...]`` (15-D or 21-D) and ``action`` the
    batch of actions in [-1, 1] (clipped), both torch tensors; differentiable in ``action``.
    The gripper position is the exact forward kinematics of the commanded joint target
    (the simulator may fall short of it near the table or a joint limit).
    """
    import torch

    target = obs[:, :6] + max_joint_step * torch.clamp(action, -1.0, 1.0)
    g = gripper_centre_torch(target)
    return torch.cat([g - obs[:, 9:12], g - obs[:, 12:15]], dim=-1)


#: The model's grasp rule (:func:`lookahead_model`): the cube moves with the gripper while
#: it lies within this distance of the gripper centre (``EnvConfig.grasp_radius`` 0.02 m
#: triggers the grasp; the held cube slides up to ~1 cm in the fingers).
LOOKAHEAD_HELD_RADIUS = 0.03


def reward_from_distances_torch(d_bg: Any, d_by: Any, cfg: RewardParams) -> Any:
    """:func:`reward_from_distances` without a collision, batched and differentiable
    (torch tensors of distances)."""
    import torch

    return cfg.e1 / torch.clamp(d_bg, min=cfg.min_distance) + cfg.e2 / torch.clamp(d_by, min=cfg.min_distance)


@functools.lru_cache(maxsize=1)
def _default_env_config() -> Any:
    from .config import EnvConfig

    return EnvConfig()


def lookahead_model(obs: Any, action: Any) -> tuple[Any, Any]:
    """A known one-step model of the task for ``klsac_core`` (``actor.lookahead:
    ur5_sim_bridge.envs.task:lookahead_model``): the predicted next state and Eq. (26)
    reward of the commanded joint increment, differentiable in ``action``.

    The arm reaches its commanded target ``theta + max_joint_step a`` (``EnvConfig``'s step,
    ``a`` clipped to [-1, 1]); the gripper goes to its forward kinematics ``g'``; the cube stays where it is,
    or moves with the gripper (``b + g' - g``) when it lies within
    :data:`LOOKAHEAD_HELD_RADIUS` of it; the target and the obstacles stay. The reward is
    Eq. (26) at that state with the default ``EnvConfig`` (no contact term: the model knows
    neither the table nor the obstacles; a contact's cost is the critic's to know).

    Args:
        obs: ``(B, 15)`` or ``(B, 21)`` torch tensor of states ``[theta, g, b, y, ...]``.
        action: ``(B, 6)`` torch tensor of actions.

    Returns:
        ``(next_obs, reward)``: ``(B, D)`` and ``(B,)`` tensors.
    """
    import torch

    cfg = _default_env_config()
    theta2 = obs[:, :6] + cfg.max_joint_step * torch.clamp(action, -1.0, 1.0)
    g, b = obs[:, 6:9], obs[:, 9:12]
    g2 = gripper_centre_torch(theta2).to(obs.dtype)
    held = (torch.linalg.norm(g - b, dim=-1) < LOOKAHEAD_HELD_RADIUS).to(obs.dtype)[:, None]
    b2 = b + held * (g2 - g)
    nxt = torch.cat([theta2, g2, b2, obs[:, 12:]], dim=-1)
    reward = reward_from_distances_torch(torch.linalg.norm(g2 - b2, dim=-1), torch.linalg.norm(b2 - obs[:, 12:15], dim=-1),
                                         cfg)
    return nxt, reward


#: Width [m] of the smooth table-contact edge of :func:`lookahead_model_contact`.
LOOKAHEAD_CONTACT_WIDTH = 0.002


def lookahead_model_contact(obs: Any, action: Any) -> tuple[Any, Any, Any]:
    """:func:`lookahead_model` plus the probability that the episode goes on after the step
    (``actor.lookahead: ur5_sim_bridge.envs.task:lookahead_model_contact``): the env ends an
    episode on a contact of the arm or gripper with the table or an obstacle. Each contact
    is a smooth edge of width :data:`LOOKAHEAD_CONTACT_WIDTH` in a clearance, so that the
    actor's gradient sees it (0.5 at the touching pose), and the continuation is their product:

    * the table: the fingertips (:data:`~ur5_sim_bridge.envs.kinematics.FINGERTIP_BELOW_CENTRE`
      below the predicted gripper centre ``g'``) above the table top,
      ``sigmoid((g'_z - FINGERTIP_BELOW_CENTRE - table_top) / width)``;
    * each obstacle (21-D states): the gripper, an axis-aligned box around ``g'``
      (:data:`~ur5_sim_bridge.envs.kinematics.GRIPPER_HALF_XY_OPEN`, or ``..._HOLDING`` with
      the cube held, from the fingertips or the held cube's bottom up) against the obstacle
      box (``EnvConfig.obstacle_size`` around its centre): ``sigmoid(max(gap_x, gap_y, gap_z)
      / width)``, the largest separating gap of the two boxes (> 0: apart).

    The geometry comes from the state, as on a cell: the table top is the target's height
    less half the cube (``y_z - object_size / 2``: the target is where the cube's centre
    rests), the obstacles are their centres; only the sizes are ``EnvConfig``'s. The
    predicted pose is the step's end; the sweep between and the arm's other links are not
    modelled. Where the task penalises a collision (Eq. (27): the obstacle task, or
    ``EnvConfig.e3_without_obstacles``), the reward is its expectation under the edge,
    ``r^ - e3 (1 - continuation)``; Eq. (26) has no collision term, so in the task without
    obstacles the reward is :func:`lookahead_model`'s.

    Returns:
        ``(next_obs, reward, continuation)``: ``(B, D)``, ``(B,)`` and ``(B,)`` tensors.
    """
    import torch

    nxt, reward = lookahead_model(obs, action)
    cfg = _default_env_config()
    g2, b2 = nxt[:, 6:9], nxt[:, 9:12]
    table_top = obs[:, 14] - 0.5 * cfg.object_size
    cont = torch.sigmoid((g2[:, 2] - FINGERTIP_BELOW_CENTRE - table_top) / LOOKAHEAD_CONTACT_WIDTH)
    obstacles = obs.shape[1] == OBS_DIM_OBSTACLES
    if obstacles:
        held = (torch.linalg.norm(obs[:, 6:9] - obs[:, 9:12], dim=-1) < LOOKAHEAD_HELD_RADIUS).to(obs.dtype)
        open_xy = torch.as_tensor(GRIPPER_HALF_XY_OPEN, dtype=obs.dtype)
        holding_xy = torch.as_tensor(GRIPPER_HALF_XY_HOLDING, dtype=obs.dtype)
        half_xy = open_xy + held[:, None] * (holding_xy - open_xy)
        bottom = (1.0 - held) * (g2[:, 2] - FINGERTIP_BELOW_CENTRE) + held * (b2[:, 2] - 0.5 * cfg.object_size)
        obstacle_half_xy = 0.5 * torch.as_tensor(cfg.obstacle_size[:2], dtype=obs.dtype)
        for k in range(2):
            centre = obs[:, 15 + 3 * k: 18 + 3 * k]
            gap_xy = torch.abs(g2[:, :2] - centre[:, :2]) - half_xy - obstacle_half_xy
            gap_z = bottom - (centre[:, 2] + 0.5 * cfg.obstacle_size[2])
            gap = torch.cat([gap_xy, gap_z[:, None]], dim=-1).amax(dim=-1)
            cont = cont * torch.sigmoid(gap / LOOKAHEAD_CONTACT_WIDTH)
    if obstacles or cfg.e3_without_obstacles:
        reward = reward - cfg.e3 * (1.0 - cont)
    return nxt, reward, cont


def lookahead_model_contact_last_action(obs: Any, action: Any) -> tuple[Any, Any, Any]:
    """:func:`lookahead_model_contact` for states with the previous increment appended
    (``EnvConfig.observe_last_action``): the model of the state without it, and the next
    state's previous increment is this action (clipped to [-1, 1])."""
    import torch

    nxt, reward, cont = lookahead_model_contact(obs[:, :-6], action)
    return torch.cat([nxt, torch.clamp(action, -1.0, 1.0).to(nxt.dtype)], dim=-1), reward, cont


class HeldObject:
    """Where a grasped object is when the camera cannot see it.

    The cube's marker faces up, so the closed gripper hides it: after the grasp the last
    perceived pose stays where the cube *was*, while the cube moves with the gripper. The
    rule: while the gripper holds the object and the perceived pose is not of this state,
    the object is at ``g + offset``, where ``offset`` is the perceived object minus the
    gripper centre at the first held state (the cube did not move between its last
    sighting and the grasp; the fingers hold it rigidly after it). After the release the
    object stays where it was let go (the gripper above it still hides the marker) until a
    fresh perception replaces that estimate.

    The cell's ``policy_node`` builds its state with it; the environment does too with
    ``EnvConfig.observe_held_object``, so that a policy is trained on the estimate a cell
    can make rather than on the friction-held cube's true position (docs/real_cell.md,
    "The grasp on a cell").
    """

    def __init__(self) -> None:
        self.offset: NDArray[np.float64] | None = None
        self.released_at: NDArray[np.float64] | None = None

    def reset(self) -> None:
        """Forget everything (a new episode: a new layout)."""
        self.offset = None
        self.released_at = None

    def position(self, grasped: bool, gripper: ArrayLike, perceived: ArrayLike, fresh: bool) -> NDArray[np.float64]:
        """Object position for the policy's state.

        Args:
            grasped: the gripper holds the object now (sim: ``TaskStatus.grasped``).
            gripper: gripper centre ``g`` of this state, base_link.
            perceived: the newest perceived object position, base_link.
            fresh: ``perceived`` was measured in this state (not a held-over pose).
        """
        g = np.asarray(gripper, dtype=np.float64)
        b = np.asarray(perceived, dtype=np.float64)
        if fresh:
            self.released_at = None
            self.offset = (b - g) if grasped else None
            return b
        if not grasped:
            if self.offset is not None:  # just released: the object rests where it was let go
                self.released_at = g + self.offset
                self.offset = None
            return self.released_at.copy() if self.released_at is not None else b
        if self.offset is None:
            self.offset = b - g
            self.released_at = None
        return g + self.offset


#: A marker turned further than this from the camera is not found (ArUco's corners
#: degenerate at grazing views; ``tests/perception/test_perception_sim_accuracy.py``).
MARKER_MAX_VIEW_ANGLE = math.radians(70.0)


def marker_visible(T_base_marker: ArrayLike, T_base_camera: ArrayLike, K: ArrayLike, width: int, height: int,
                   size: float, max_view_angle: float = MARKER_MAX_VIEW_ANGLE) -> bool:
    """Whether a camera finds a square marker of side ``size`` at ``T_base_marker`` (its frame:
    z out of the face): its four corners project inside the ``width`` x ``height`` image of
    intrinsics ``K`` from the optical frame ``T_base_camera`` (z forward), in front of the
    camera, and its face is turned to the camera by at most ``max_view_angle``. A geometric
    model of detection (no occlusion): ``RandomizedEnv``'s camera-seen gripper
    (``EnvConfig.observe_camera_gripper``) is seen only when its marker is."""
    Tm = np.asarray(T_base_marker, dtype=np.float64)
    Tc = np.asarray(T_base_camera, dtype=np.float64)
    k = np.asarray(K, dtype=np.float64)
    to_cam = Tc[:3, 3] - Tm[:3, 3]
    dist = float(np.linalg.norm(to_cam))
    if dist < 1e-9 or float(Tm[:3, 2] @ to_cam) / dist < math.cos(max_view_angle):
        return False
    h = 0.5 * size
    corners = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    pts_base = corners @ Tm[:3, :3].T + Tm[:3, 3]
    pts_cam = (pts_base - Tc[:3, 3]) @ Tc[:3, :3]
    if np.any(pts_cam[:, 2] <= 1e-6):
        return False
    uv = pts_cam @ k.T
    u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    return bool(np.all((u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)))


class CameraGripper:
    """The gripper centre the camera sees (``EnvConfig.observe_camera_gripper``) as a
    correction of the forward kinematics of the measured joints.

    A sighting of the gripper's marker stamped ``t`` gives ``c = g_seen - fk(q(t))`` with the
    measured joint state of that stamp (from a short history, the nearest within
    ``tolerance_ns``); the state's gripper centre is ``fk(q) + c`` of the latest sighting, and
    ``fk(q)`` before any (the kinematics alone, as a state without the camera). With the
    marker seen at the state's stamp that is the camera's point; while it is hidden or out of
    view the point moves with the measured joints, and the calibration error ``fk`` carries
    changes little over a few steps. ``RandomizedEnv`` (the stamp: the step) and
    ``policy_node gripper_source: camera`` (the marker pose's header stamp) both use it.
    """

    def __init__(self, fk: Callable[[NDArray[np.float64]], NDArray[np.float64]] = gripper_centre,
                 tolerance_ns: int = 0, history: int = 1024) -> None:
        if tolerance_ns < 0 or history < 1:
            raise ValueError(f"tolerance_ns must be >= 0 and history >= 1, got {tolerance_ns}, {history}")
        self._fk = fk
        self._tol = int(tolerance_ns)
        self._joints: deque[tuple[int, NDArray[np.float64]]] = deque(maxlen=history)
        self._correction: NDArray[np.float64] | None = None
        self._sighting_stamp: int | None = None

    @property
    def seen(self) -> bool:
        """Whether a sighting has been paired since the last reset."""
        return self._correction is not None

    def reset(self) -> None:
        """Forget the joint history and the correction."""
        self._joints.clear()
        self.forget_correction()

    def forget_correction(self) -> None:
        """Forget the correction only (an episode start, a bad marker message)."""
        self._correction = None
        self._sighting_stamp = None

    def add_joints(self, stamp_ns: int, q: ArrayLike) -> None:
        """Remember a measured joint state."""
        self._joints.append((int(stamp_ns), np.array(q, dtype=np.float64)))

    def joints_at(self, stamp_ns: int) -> NDArray[np.float64] | None:
        """The remembered joint state nearest ``stamp_ns`` if within the tolerance, else None
        (newest first; the states arrive in stamp order, so the scan ends at the first one older
        than the tolerance)."""
        best: tuple[int, NDArray[np.float64]] | None = None
        for t, q in reversed(self._joints):
            if best is None or abs(t - stamp_ns) < abs(best[0] - stamp_ns):
                best = (t, q)
            if t < stamp_ns - self._tol:
                break
        return best[1] if best is not None and abs(best[0] - stamp_ns) <= self._tol else None

    def sighting(self, seen: ArrayLike, stamp_ns: int) -> bool:
        """Take the gripper centre ``seen`` by the camera at ``stamp_ns``; False (the previous
        correction kept) when no joint state of that stamp is remembered. The same sighting
        twice is taken once."""
        if self._sighting_stamp == int(stamp_ns):
            return True
        q = self.joints_at(int(stamp_ns))
        if q is None:
            return False
        self._correction = np.asarray(seen, dtype=np.float64) - self._fk(q)
        self._sighting_stamp = int(stamp_ns)
        return True

    def gripper(self, q: ArrayLike) -> NDArray[np.float64]:
        """The state's gripper centre at the measured joints ``q``."""
        g = self._fk(np.asarray(q, dtype=np.float64))
        return g if self._correction is None else g + self._correction
