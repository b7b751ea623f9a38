"""Scripted IK expert: proves both tasks are solvable within 20 steps at the chosen
action scale and serves as the reference policy of the benchmarks.

The expert reads the observation (joints, gripper centre, cube, target, obstacles) and,
when given, the step ``info`` (``grasped`` / ``released``). It plans tool-down TCP
waypoints, solves each with ``kinematics.ik_tcp`` (seeded with the previous solution, so
the arm stays on the home pose's IK branch) and follows the joint-space polyline through
them, at most ``max_joint_step`` per joint and step (the action's L-infinity norm is <= 1).
Within one phase the remaining step budget carries over to the next waypoint, so
intermediate waypoints cost no extra steps.

Phases: PICK (pre-grasp above the cube, then straight down to the cube centre; the env
closes the gripper there), MOVE (lift, carry above the target, lower until the env
releases the cube), RETREAT (up 5 cm, then hold still).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import EnvConfig
from .kinematics import fk_tcp, ik_tcp, tool_down_rotation

__all__ = ["Phase", "ScriptedExpert"]


class Phase(IntEnum):
    PICK = 0
    MOVE = 1
    RETREAT = 2


class ScriptedExpert:
    """IK-based pick-and-place policy for ``UR5GraspEnv`` (``act(obs, info) -> action``).

    Args:
        cfg: the environment's config (action scale, cube size, obstacle height).
        obstacles: approach and carry above the obstacle tops (the 21-D task).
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
        z_rest = self.cfg.target_z
        if obstacles:
            # Cube bottom 3 cm above the obstacle tops.
            top = self.cfg.table_top_z + self.cfg.obstacle_size[2]
            self.travel_height = top + 0.5 * self.cfg.object_size + 0.03 - z_rest
        else:
            self.travel_height = 0.05
        self.reset()

    def reset(self) -> None:
        """Forget the plan (call after every env reset)."""
        self.phase = Phase.PICK
        self._path: list[NDArray[np.float64]] = []
        self._goal: NDArray[np.float64] | None = None

    # -------------------------------------------------------------------------------------
    def act(self, obs: ArrayLike, info: dict[str, Any] | None = None) -> NDArray[np.float32]:
        """Action (6,) in [-1, 1] for observation ``obs`` and the last ``info`` (optional)."""
        o = np.asarray(obs, dtype=np.float64)
        q, g, b, y = o[0:6], o[6:9], o[9:12], o[12:15]
        grasped = None if info is None else bool(info.get("grasped", False))
        released = None if info is None else bool(info.get("released", False))
        self._update(q, g, b, y, grasped, released)
        return self._follow(q)

    # -------------------------------------------------------------------------------------
    def _plan(self, q: NDArray[np.float64], points: list[NDArray[np.float64]]) -> None:
        """IK for a chain of TCP points, each seeded with the previous solution."""
        self._path = []
        seed = q
        for pt in points:
            sol, _ = ik_tcp(pt, self._rot, seed)
            self._path.append(sol)
            seed = sol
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

    def _pick_plan(self, q: NDArray[np.float64], g: NDArray[np.float64], b: NDArray[np.float64]) -> None:
        up = np.array([0.0, 0.0, 1.0])
        pre = b + self.travel_height * up
        points = [g + 0.5 * (pre - g), pre, b + 0.5 * self.travel_height * up, b]
        self._plan(q, points)

    def _update(
        self,
        q: NDArray[np.float64],
        g: NDArray[np.float64],
        b: NDArray[np.float64],
        y: NDArray[np.float64],
        grasped: bool | None,
        released: bool | None,
    ) -> None:
        up = np.array([0.0, 0.0, 1.0])
        if self.phase == Phase.PICK:
            if self._goal is None:
                self._pick_plan(q, g, b)
            holding = grasped if grasped is not None else self._at_goal(q)
            if holding:
                self.phase = Phase.MOVE
                offset = g - b  # where the cube sits in the grip
                lift = g + self.travel_height * up
                above = y + offset + self.travel_height * up
                place = y + offset + 0.004 * up
                self._plan(q, [lift, lift + 0.5 * (above - lift), above,
                               y + offset + 0.5 * self.travel_height * up, place])
            elif grasped is False and self._at_goal(q):
                self._pick_plan(q, g, b)  # at the cube but no grasp: go round again
        elif self.phase == Phase.MOVE:
            if released or (released is None and self._at_goal(q)):
                self.phase = Phase.RETREAT
                self._plan(q, [g + 0.05 * up])
            elif grasped is False:
                self.phase = Phase.PICK  # the cube slipped out: pick it up again
                self._pick_plan(q, g, b)
