"""Evaluation episodes over topics: reset the simulator, watch the task until it ends.

:class:`EpisodeRunner` is a plain rclpy node (no policy inside): it calls
``/klsac/sim/reset`` with a seed, records ``/klsac/task/status``, ``/joint_states``, the
ground-truth and perceived object poses and the policy's ``/klsac/policy/command``
messages, and returns one :class:`EpisodeResult` per episode. The policy node and the
simulator run in their own processes; this is what the demo and the multi-process tests
use.

Metrics follow ``klsac_core.training.evaluate`` so the two can be compared episode by
episode: ``success`` is the task's success flag seen at any step, ``length`` the number
of control steps, ``episode_return`` the sum of rewards; ``grasped`` is the grasp flag
seen at any step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from klsac_interfaces.msg import JointIncrement, TaskStatus
from klsac_interfaces.srv import ResetEpisode
from ur5_sim_bridge.conversions import (
    JOINT_NAMES,
    joint_positions_by_name,
    pose_position,
    record_qos,
    stamp_to_ns,
)
from ur5_sim_bridge.envs.kinematics import gripper_centre

__all__ = ["EpisodeResult", "EpisodeRunner", "distinct_steps", "summarize"]


#: Longest wait, after an episode ends, for the commands of its last states [s].
_COMMAND_GRACE_S = 10.0  # only spent when a command record is still missing (a loaded machine)

@dataclass
class EpisodeResult:
    """One episode run over topics.

    Attributes:
        seed: reset seed.
        length: control steps.
        episode_return: sum of the step rewards.
        grasped: the cube was held at some step.
        success: the cube was at the target at some step (``klsac_core`` definition).
        final_success: ... at the last step.
        collision / terminated / truncated: how it ended (``collision``: any state's
            ``TaskStatus.collision``).
        collision_step: the first state's step with ``TaskStatus.collision`` (-1: none); a
            collision ends the episode (``EnvConfig.terminate_on_collision``), so an episode
            that goes on after it shows a flag the in-process count would not.
        final_gripper_object_distance / final_object_target_distance: [m] at the end.
        stalled: no step for ``step_timeout`` (counted as a failure).
        wall_time: seconds from the reset request to the episode end.
        latencies_ms: policy node ``/joint_states`` receipt -> command publish [ms].
        compute_ms: policy node inputs complete -> command publish [ms].
        blocked: JointIncrement messages that were not sent, by reason.
        unanswered: non-terminal states whose JointIncrement record never arrived here
            (within the grace period after the episode end).
        unanswered_steps: their task-status step numbers (a diagnostic).
        gripper_path / object_path / perceived_path: (n, 3) positions per step (the gripper
            by forward kinematics of the reported joints).
        perception_errors_mm: per step with both, |perceived - ground-truth cube position| [mm]
            (the perceived pose of that step's stamp).
        perception_missing: steps without a perceived pose of their stamp.
        target: target position.
    """

    seed: int
    length: int = 0
    episode_return: float = 0.0
    grasped: bool = False
    success: bool = False
    final_success: bool = False
    collision: bool = False
    collision_step: int = -1
    terminated: bool = False
    truncated: bool = False
    final_gripper_object_distance: float = math.nan
    final_object_target_distance: float = math.nan
    stalled: bool = False
    wall_time: float = 0.0
    latencies_ms: list[float] = field(default_factory=list)
    compute_ms: list[float] = field(default_factory=list)
    blocked: dict[str, int] = field(default_factory=dict)
    unanswered: int = 0
    unanswered_steps: list[int] = field(default_factory=list)
    gripper_path: list[list[float]] = field(default_factory=list)
    object_path: list[list[float]] = field(default_factory=list)
    perceived_path: list[list[float]] = field(default_factory=list)
    perception_errors_mm: list[float] = field(default_factory=list)
    perception_missing: int = 0
    target: list[float] = field(default_factory=list)

    def to_dict(self, with_paths: bool = False) -> dict[str, Any]:
        d = asdict(self)
        if not with_paths:
            for key in ("gripper_path", "object_path", "perceived_path", "latencies_ms", "compute_ms"):
                d.pop(key)
        return d


def distinct_steps(statuses: Sequence[Any]) -> int:
    """Number of different states (header stamps) among task status messages: a simulator
    waiting for a command republishes the same state, which is not progress."""
    return len({stamp_to_ns(s.header.stamp) for s in statuses})


class EpisodeRunner(Node):
    """Drives evaluation episodes of the simulator over its reset service and topics."""

    def __init__(self, name: str = "klsac_evaluator", **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self._reset = self.create_client(ResetEpisode, "/klsac/sim/reset")
        self._status: list[TaskStatus] = []
        self._commands: list[JointIncrement] = []
        self._joints: dict[int, np.ndarray] = {}
        self._gt: dict[int, np.ndarray] = {}
        self._perceived: dict[int, np.ndarray] = {}
        self._targets: dict[int, np.ndarray] = {}
        self.camera_calibrated = False
        records = record_qos(history=True)  # every per-step record must arrive (see its docstring)
        self._status_sub = self.create_subscription(TaskStatus, "/klsac/task/status", self._status.append, records)
        self._command_sub = self.create_subscription(
            JointIncrement, "/klsac/policy/command", self._commands.append, records
        )
        self._joints_sub = self.create_subscription(JointState, "/joint_states", self._on_joints, reliable)
        self.create_subscription(PoseStamped, "/klsac/sim/object_pose", self._on_gt, reliable)
        self.create_subscription(PoseStamped, "/klsac/object_pose", self._on_perceived, reliable)
        self.create_subscription(PoseStamped, "/klsac/task/target_pose", self._on_target, reliable)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(PoseStamped, "/object_localizer/camera_pose", self._on_camera_pose, latched)

    # -- callbacks -------------------------------------------------------------------------
    def _on_joints(self, msg: JointState) -> None:
        try:
            self._joints[stamp_to_ns(msg.header.stamp)] = joint_positions_by_name(msg.name, msg.position, JOINT_NAMES)
        except ValueError:
            pass

    def _on_gt(self, msg: PoseStamped) -> None:
        self._gt[stamp_to_ns(msg.header.stamp)] = pose_position(msg)

    def _on_perceived(self, msg: PoseStamped) -> None:
        self._perceived[stamp_to_ns(msg.header.stamp)] = pose_position(msg)

    def _on_target(self, msg: PoseStamped) -> None:
        self._targets[stamp_to_ns(msg.header.stamp)] = pose_position(msg)

    def _on_camera_pose(self, msg: PoseStamped) -> None:
        self.camera_calibrated = True

    # -- helpers ---------------------------------------------------------------------------
    def spin_until(self, done: Callable[[], bool], timeout: float, executor: Any) -> bool:
        """Spin ``executor`` until ``done()`` or ``timeout`` seconds; returns ``done()``."""
        deadline = time.monotonic() + timeout
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return done()
            executor.spin_once(timeout_sec=min(0.05, remaining))
        return True

    def wait_ready(
        self, executor: Any, timeout: float = 60.0, need_policy: bool = True, need_camera: bool = False
    ) -> None:
        """Wait for the reset service, the policy node and (optionally) a calibrated camera.

        Raises:
            TimeoutError: naming what did not come up.
        """
        # matched endpoints (not only discovered ones), so no message of the first episode is lost
        checks: list[tuple[str, Callable[[], bool]]] = [
            ("/klsac/sim/reset", self._reset.service_is_ready),
            ("sim_node topics", lambda: self._status_sub.get_publisher_count() > 0
             and self._joints_sub.get_publisher_count() > 0),
        ]
        if need_policy:
            checks.append(("policy_node", lambda: self._command_sub.get_publisher_count() > 0))
        if need_camera:
            checks.append(("object_localizer calibration", lambda: self.camera_calibrated))
        deadline = time.monotonic() + timeout
        for name, check in checks:
            if not self.spin_until(check, max(0.0, deadline - time.monotonic()), executor):
                raise TimeoutError(f"{name} not ready after {timeout:.0f} s")

    def run_episode(self, seed: int, executor: Any, step_timeout: float = 10.0) -> EpisodeResult:
        """Reset with ``seed`` and follow the episode until it terminates or truncates.

        Raises:
            RuntimeError: the reset service failed.
        """
        t0 = time.monotonic()
        for _attempt in range(50):  # the sim rate-limits resets: wait for a token
            future = self._reset.call_async(ResetEpisode.Request(seed=int(seed)))
            if not self.spin_until(future.done, 30.0, executor) or future.result() is None:
                raise RuntimeError(f"reset(seed={seed}) did not answer")
            resp = future.result()
            if resp.success or not resp.message.startswith("rate limited"):
                break
            self.spin_until(lambda: False, 0.25, executor)
        if not resp.success:
            raise RuntimeError(f"reset(seed={seed}) failed: {resp.message}")
        episode, start_ns = int(resp.episode), stamp_to_ns(resp.stamp)
        result = EpisodeResult(seed=int(seed))
        last_step_time = time.monotonic()
        seen = 0

        def episode_status() -> list[TaskStatus]:
            return [s for s in self._status if s.episode == episode]

        def finished() -> bool:
            nonlocal last_step_time, seen
            mine = episode_status()
            steps = distinct_steps(mine)  # the lock-step sim re-sends an unanswered state
            if steps > seen:
                seen = steps
                last_step_time = time.monotonic()
            return bool(mine) and (mine[-1].terminated or mine[-1].truncated)

        while not finished():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - last_step_time > step_timeout:
                result.stalled = True
                break
        # let the last command / pose messages of the episode arrive
        end_deadline = time.monotonic() + 0.2
        while time.monotonic() < end_deadline:
            executor.spin_once(timeout_sec=0.02)

        def answered() -> bool:
            """Every state but the terminal one has its command (same stamp): the command
            topic can lag the status topic, and late commands would be dropped unseen."""
            states = sorted({stamp_to_ns(s.header.stamp) for s in episode_status()})[:-1]
            have = {stamp_to_ns(c.header.stamp) for c in self._commands}
            return all(k in have for k in states)

        if not result.stalled:
            self.spin_until(answered, _COMMAND_GRACE_S, executor)
        have = {stamp_to_ns(c.header.stamp) for c in self._commands}
        by_stamp = {stamp_to_ns(s.header.stamp): int(s.step) for s in episode_status()}
        result.unanswered_steps = [by_stamp[k] for k in sorted(by_stamp)[:-1] if k not in have]
        result.unanswered = len(result.unanswered_steps)
        result.wall_time = time.monotonic() - t0
        statuses = {stamp_to_ns(s.header.stamp): s for s in episode_status()}
        ordered = [statuses[k] for k in sorted(statuses)]
        if ordered:
            last = ordered[-1]
            result.length = int(last.step)
            result.episode_return = float(last.episode_return)
            result.grasped = any(s.grasped for s in ordered)
            result.success = any(s.success for s in ordered)
            result.final_success = bool(last.success)
            result.collision = any(s.collision for s in ordered)
            result.collision_step = next((int(s.step) for s in ordered if s.collision), -1)
            result.terminated = bool(last.terminated)
            result.truncated = bool(last.truncated)
            result.final_gripper_object_distance = float(last.gripper_object_distance)
            result.final_object_target_distance = float(last.object_target_distance)
        stamps = sorted(k for k in statuses if k >= start_ns)
        for k in stamps:
            if k in self._joints:
                result.gripper_path.append(gripper_centre(self._joints[k]).tolist())
            if k in self._gt:
                result.object_path.append(self._gt[k].tolist())
            if k in self._perceived:
                result.perceived_path.append(self._perceived[k].tolist())
                if k in self._gt:
                    result.perception_errors_mm.append(1e3 * float(np.linalg.norm(self._perceived[k] - self._gt[k])))
            else:
                result.perception_missing += 1
        cmds = [c for c in self._commands if stamp_to_ns(c.header.stamp) in statuses]
        result.latencies_ms = [float(c.latency_ms) for c in cmds if c.sent]
        result.compute_ms = [float(c.compute_ms) for c in cmds if c.sent]
        for c in cmds:
            if not c.sent:
                result.blocked[c.blocked_reason] = result.blocked.get(c.blocked_reason, 0) + 1
        targets = [self._targets[k] for k in stamps if k in self._targets]
        if targets:
            result.target = targets[0].tolist()
        self._forget(statuses)
        return result

    def _forget(self, statuses: dict[int, TaskStatus]) -> None:
        keep = max(statuses) if statuses else 0
        # in place: the subscriptions append to these very lists
        self._status[:] = [s for s in self._status if stamp_to_ns(s.header.stamp) > keep]
        self._commands[:] = [c for c in self._commands if stamp_to_ns(c.header.stamp) > keep]
        for d in (self._joints, self._gt, self._perceived, self._targets):
            for k in [k for k in d if k <= keep]:
                del d[k]


def summarize(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Aggregate episode results: success rates, mean final distance, latency percentiles."""
    n = len(results)
    lat = np.array([v for r in results for v in r.latencies_ms], dtype=np.float64)
    comp = np.array([v for r in results for v in r.compute_ms], dtype=np.float64)

    def rate(key: str) -> float:
        return float(np.mean([bool(getattr(r, key)) for r in results])) if n else math.nan

    def pct(q: float) -> float:
        return float(np.percentile(lat, q)) if lat.size else math.nan

    return {
        "episodes": n,
        "grasp_success": rate("grasped"),
        "place_success": rate("success"),
        "final_place_success": rate("final_success"),
        "stalled": int(sum(r.stalled for r in results)),
        "collisions": int(sum(r.collision for r in results)),
        "mean_final_gripper_object_distance": float(np.mean([r.final_gripper_object_distance for r in results]))
        if n
        else math.nan,
        "mean_final_object_target_distance": float(np.mean([r.final_object_target_distance for r in results]))
        if n
        else math.nan,
        "mean_length": float(np.mean([r.length for r in results])) if n else math.nan,
        "latency_ms_p50": pct(50),
        "latency_ms_p99": pct(99),
        "latency_ms_max": float(lat.max()) if lat.size else math.nan,
        "compute_ms_p50": float(np.percentile(comp, 50)) if comp.size else math.nan,
        "compute_ms_p99": float(np.percentile(comp, 99)) if comp.size else math.nan,
        "commands": int(lat.size),
        "unanswered_states": int(sum(r.unanswered for r in results)),
        "mean_episode_wall_time": float(np.mean([r.wall_time for r in results])) if n else math.nan,
    }
