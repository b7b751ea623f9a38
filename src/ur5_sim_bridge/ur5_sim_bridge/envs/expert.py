"""Scripted IK expert: proves both tasks are solvable within 20 steps at the chosen
action scale and serves as the reference policy of the benchmarks.

The expert reads the observation (joints, gripper centre, cube, target, obstacles) and,
when given, the step ``info`` (``grasped`` / ``released``). For each phase it builds a few
candidate tool-down TCP polylines, discards those whose sweep (the gripper as a box, with a
margin) would touch an obstacle, solves the rest with ``kinematics.ik_tcp`` (seeded with
the previous solution, so the arm stays on the home pose's IK branch) and follows the one
with the shortest joint-space path, at most ``max_joint_step`` per joint and step (the
action's L-infinity norm is <= 1). The remaining step budget carries over to the next
waypoint, so intermediate waypoints cost no extra steps.

Phases: PICK (transit to a pre-grasp point above the cube, straight down to its centre; the
env closes the gripper there), MOVE (up, across - rising and falling as a trapezoid, high
enough over the obstacles - and down until the env releases the cube at the target),
RETREAT (up 5 cm, then hold still).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import EnvConfig
from .kinematics import (
    FINGERTIP_BELOW_CENTRE,
    GRIPPER_HALF_XY_HOLDING,
    GRIPPER_HALF_XY_OPEN,
    fk_tcp,
    ik_tcp,
    tool_down_rotation,
)

__all__ = ["Phase", "ScriptedExpert"]

_UP = np.array([0.0, 0.0, 1.0])
#: Clearance the planned (Cartesian) sweep keeps to an obstacle box: the executed
#: joint-space path deviates from it by millimetres between the waypoints.
_XY_MARGIN = 0.015
_Z_MARGIN = 0.015


class Phase(IntEnum):
    PICK = 0
    MOVE = 1
    RETREAT = 2


class ScriptedExpert:
    """IK-based pick-and-place policy for ``UR5GraspEnv`` (``act(obs, info) -> action``).

    Args:
        cfg: the environment's config (action scale, cube size, obstacle height).
        obstacles: plan around the two obstacles of the observation (the 21-D task).
        reach_tolerance: joint distance [rad] at which the last waypoint counts as reached.
    """

    def __init__(self, cfg: EnvConfig | None = None, obstacles: bool = False,
                 reach_tolerance: float = 0.01) -> None:
        self.cfg = cfg or EnvConfig()
        self.obstacles = obstacles
        self.reach_tolerance = reach_tolerance
        home_rot = fk_tcp(self.cfg.home_q)[:3, :3]
        # Keep the home yaw: the fingers close along base x, square to the cube faces.
        self._rot = tool_down_rotation(float(np.arctan2(home_rot[1, 0], home_rot[0, 0])))
        #: Candidate travel heights above the cube's resting height. With obstacles the
        #: last (fallback) one puts the cube bottom 3 cm above the obstacle tops; each phase
        #: takes the shortest candidate path whose transit clears every obstacle.
        self.heights: tuple[float, ...] = (0.05,)
        if obstacles:
            top = self.cfg.table_top_z + self.cfg.obstacle_size[2]
            safe = top + 0.5 * self.cfg.object_size + 0.03 - self.cfg.target_z
            self.heights = tuple(h for h in (0.05, 0.075) if h < safe) + (safe,)
        self._obstacles = np.zeros((0, 3))
        self.reset()

    def reset(self) -> None:
        """Forget the plan (call after every env reset)."""
        self.phase = Phase.PICK
        self._path: list[NDArray[np.float64]] = []
        self._goal: NDArray[np.float64] | None = None
        self._grip_offset = np.zeros(3)

    # -------------------------------------------------------------------------------------
    def act(self, obs: ArrayLike, info: dict[str, Any] | None = None) -> NDArray[np.float32]:
        """Action (6,) in [-1, 1] for observation ``obs`` and the last ``info`` (optional)."""
        o = np.asarray(obs, dtype=np.float64)
        q, g, b, y = o[0:6], o[6:9], o[9:12], o[12:15]
        self._obstacles = o[15:21].reshape(-1, 3) if self.obstacles else np.zeros((0, 3))
        grasped = None if info is None else bool(info.get("grasped", False))
        released = None if info is None else bool(info.get("released", False))
        self._update(q, g, b, y, grasped, released)
        return self._follow(q)

    # -------------------------------------------------------------------------------------
    def _solve(self, q: NDArray[np.float64], points: list[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
        """IK for a chain of TCP points, each seeded with the previous solution."""
        path = []
        seed = q
        for pt in points:
            seed, _ = ik_tcp(pt, self._rot, seed)
            path.append(seed)
        return path

    def _plan(self, q: NDArray[np.float64], points: list[NDArray[np.float64]]) -> None:
        """Follow the joint-space polyline through ``points`` (TCP positions)."""
        self._path = self._solve(q, points)
        self._goal = self._path[-1] if self._path else None

    def _follow(self, q: NDArray[np.float64]) -> NDArray[np.float32]:
        """Advance along the planned polyline by one step of L-inf length max_joint_step."""
        step = self.cfg.max_joint_step
        if self._goal is None:
            return np.zeros(6, dtype=np.float32)
        if not self._path:
            self._path = [self._goal]  # tracking error: keep pulling towards the goal
        pos = q.copy()
        budget = step
        while self._path and budget > 1e-9:
            delta = self._path[0] - pos
            m = float(np.max(np.abs(delta)))
            if m <= budget:
                pos = self._path.pop(0)
                budget -= m
            else:
                pos = pos + delta * (budget / m)
                budget = 0.0
        return np.clip((pos - q) / step, -1.0, 1.0).astype(np.float32)

    def _at_goal(self, q: NDArray[np.float64]) -> bool:
        return self._goal is not None and float(np.max(np.abs(self._goal - q))) < self.reach_tolerance

    # --- plans ------------------------------------------------------------------------------
    def _pick_candidates(self, g: NDArray[np.float64], b: NDArray[np.float64]) -> list[list[NDArray[np.float64]]]:
        """Transit to a pre-grasp point ``h`` above the cube, then straight down to its centre."""
        out = []
        for h in self.heights:
            pre = b + h * _UP
            out.append([g, g + 0.5 * (pre - g), pre, b + 0.5 * h * _UP, b])
        return out

    def _move_candidates(self, g: NDArray[np.float64], y: NDArray[np.float64]) -> list[list[NDArray[np.float64]]]:
        """Up by ``h_lift``, across at up to ``h`` (trapezoid: rise and fall during the
        crossing), down onto the target."""
        start, end = g, y + self._grip_offset
        out = []
        for h in self.heights:
            for h_lift in sorted({min(0.03, h), h}):
                for f in (0.25, 0.35):
                    def across(t: float, h: float = h) -> NDArray[np.float64]:
                        return start + t * (end - start) + h * _UP
                    out.append([start, start + h_lift * _UP, across(f), across(1.0 - f),
                                end + h_lift * _UP, end + 0.004 * _UP])
        return out

    def _best(self, q: NDArray[np.float64], candidates: list[list[NDArray[np.float64]]],
              holding: bool) -> None:
        """Plan the candidate with the shortest joint path among those whose transit (all but
        the vertical first/last segments) clears the obstacles; the last candidate (the
        highest) is the fallback."""
        best: tuple[float, list[NDArray[np.float64]]] | None = None
        for points in candidates:
            transit = points[1:-1] if holding else points[:-2]
            if not self._clear(transit, holding):
                continue
            path = self._solve(q, points[1:])
            cost = sum(float(np.max(np.abs(b - a))) for a, b in zip([q, *path[:-1]], path))
            if best is None or cost < best[0]:
                best = (cost, points)
        self._plan(q, (best[1] if best is not None else candidates[-1])[1:])

    def _clear(self, polyline: list[NDArray[np.float64]], holding: bool) -> bool:
        """Whether the gripper (a box: the open fingers or the housing, from the fingertips or
        the held cube's bottom up) swept along ``polyline`` keeps a margin to the obstacles.
        The fingers close along base x (home yaw, kept by the IK targets)."""
        if self._obstacles.size == 0:
            return True
        half = np.array(GRIPPER_HALF_XY_HOLDING if holding else GRIPPER_HALF_XY_OPEN)
        below = 0.02 + abs(self._grip_offset[2]) if holding else FINGERTIP_BELOW_CENTRE
        ohalf = 0.5 * np.asarray(self.cfg.obstacle_size[:2])
        top = self.cfg.table_top_z + self.cfg.obstacle_size[2]
        for a, c in zip(polyline[:-1], polyline[1:]):
            n = max(2, int(np.linalg.norm(c - a) / 0.005) + 1)
            pts = a + np.linspace(0.0, 1.0, n)[:, None] * (c - a)
            for o in self._obstacles:
                near = np.all(np.abs(pts[:, :2] - o[:2]) < half + ohalf + _XY_MARGIN, axis=1)
                if np.any(near & (pts[:, 2] - below < top + _Z_MARGIN)):
                    return False
        return True

    def _pick_plan(self, q: NDArray[np.float64], g: NDArray[np.float64], b: NDArray[np.float64]) -> None:
        # The final descent is straight down onto the cube, which the env keeps
        # obstacle_clearance away from the obstacles; the transit before it is checked.
        self._best(q, self._pick_candidates(g, b), holding=False)

    def _move_plan(self, q: NDArray[np.float64], g: NDArray[np.float64], b: NDArray[np.float64],
                   y: NDArray[np.float64]) -> None:
        self._grip_offset = g - b  # where the cube sits in the grip
        self._best(q, self._move_candidates(g, y), holding=True)

    def _update(
        self,
        q: NDArray[np.float64],
        g: NDArray[np.float64],
        b: NDArray[np.float64],
        y: NDArray[np.float64],
        grasped: bool | None,
        released: bool | None,
    ) -> None:
        if self.phase == Phase.PICK:
            if self._goal is None:
                self._pick_plan(q, g, b)
            holding = grasped if grasped is not None else self._at_goal(q)
            if holding:
                self.phase = Phase.MOVE
                self._move_plan(q, g, b, y)
            elif grasped is False and self._at_goal(q):
                self._pick_plan(q, g, b)  # at the cube but no grasp: go round again
        elif self.phase == Phase.MOVE:
            if released or (released is None and self._at_goal(q)):
                self.phase = Phase.RETREAT
                self._plan(q, [g + 0.05 * _UP])
            elif grasped is False:
                self.phase = Phase.PICK  # the cube slipped out: pick it up again
                self._pick_plan(q, g, b)
