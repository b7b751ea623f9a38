"""The grasp / release rule of the simulator, for a real gripper (pure, no ROS).

``UR5GraspEnv`` (``EnvConfig.gripper_control: "auto"``) closes the gripper when the gripper
centre comes within ``grasp_radius`` of the cube centre, reopens it (and re-arms once the
gripper centre has left the radius) if the cube slips out, and opens it when the held cube
is within ``success_tolerance`` of the target; it does not grasp again at the target.
:class:`GripperRule` applies the same rule to what a cell knows: the gripper centre from the
joint states (forward kinematics), the perceived cube and the task target. The thresholds
are read from the same ``EnvConfig`` fields (:meth:`GripperConfig.from_env`), so they have
one home.

What differs, because a real gripper reports nothing back here:

* while closed the cube is taken to move with the gripper: its position is the gripper
  centre plus the offset perceived at the close (the closed fingers hide the marker);
* a grasp counts as lost (open, re-arm as the env does) when a cube pose perceived after the
  close lies more than ``slip_distance`` from that estimate at the pose's own time (the
  gripper centre of the joint state with the same stamp: camera and joint states arrive
  with different delays, and a moving arm covers centimetres in between);
* after a release (or a lost grasp) the rule re-arms once a cube pose perceived since then
  lies farther than ``grasp_radius`` from the gripper centre and not at the target (a new
  target, or a new cube), where the env waits for the next episode; a pose from before the
  release (the marker was hidden) re-arms nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ur5_sim_bridge.envs.config import EnvConfig
from ur5_sim_bridge.envs.kinematics import TCP_OFFSET
from ur5_sim_bridge.ur_io import GripperIO

__all__ = ["GraspWait", "GripperConfig", "GripperRule"]


@dataclass(frozen=True)
class GripperConfig:
    """Settings of ``gripper_node`` (validated on construction; a bad field raises
    ``ValueError`` naming it).

    Attributes:
        grasp_radius: close when the gripper centre is this close to the cube centre [m]
            (``EnvConfig.grasp_radius``).
        success_tolerance: open when the held cube is this close to the target [m]
            (``EnvConfig.success_tolerance``).
        io: the SetIO output that drives the gripper and the state that closes it.
        tcp_offset: flange -> gripper centre along tool z [m] (the kinematics' URDF value).
        input_timeout: newest joint state older than this [s]: no decision.
        object_hold: decide on a perceived cube pose up to this old [s] (near the cube the
            gripper hides the marker; the cube does not move unless pushed or grasped).
        target_timeout: open only on a target pose up to this old [s].
        slip_distance: a cube perceived after the close this far from the held estimate [m]
            means the grasp was lost.
        call_rate: SetIO calls per second at most (token bucket, burst 2).
        call_timeout: a call unanswered this long [s] has failed.
        retry_period: wait this long after a failed call before the next try [s].
        open_on_start: command the gripper open once at start, so its state is known.
        dry_run: decide and log, call nothing.
        frame_id: frame the object and target poses must be in.
    """

    grasp_radius: float = EnvConfig.grasp_radius
    success_tolerance: float = EnvConfig.success_tolerance
    io: GripperIO = field(default_factory=GripperIO)
    tcp_offset: float = TCP_OFFSET
    input_timeout: float = 0.5
    object_hold: float = 10.0
    target_timeout: float = 1.0
    slip_distance: float = 0.05
    call_rate: float = 5.0
    call_timeout: float = 2.0
    retry_period: float = 0.5
    open_on_start: bool = True
    dry_run: bool = False
    frame_id: str = "base_link"

    def __post_init__(self) -> None:
        for name in ("grasp_radius", "success_tolerance", "input_timeout", "object_hold", "target_timeout",
                     "slip_distance", "call_rate", "call_timeout", "retry_period"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        if isinstance(self.tcp_offset, bool) or not isinstance(self.tcp_offset, (int, float)) \
                or not math.isfinite(self.tcp_offset):
            raise ValueError(f"tcp_offset: must be a finite number, got {self.tcp_offset!r}")
        if self.slip_distance <= self.grasp_radius:
            raise ValueError(f"slip_distance: must exceed grasp_radius ({self.grasp_radius}), got {self.slip_distance}")
        if not isinstance(self.io, GripperIO):
            raise ValueError(f"io: must be a GripperIO, got {type(self.io).__name__}")
        if not self.frame_id:
            raise ValueError("frame_id: must not be empty")

    @classmethod
    def from_env(cls, env: EnvConfig, **fields: object) -> GripperConfig:
        """Thresholds from the env's own fields, the rest from ``fields``."""
        return cls(grasp_radius=env.grasp_radius, success_tolerance=env.success_tolerance, **fields)  # type: ignore[arg-type]


class GripperRule:
    """The commanded gripper state (:attr:`closed`) from gripper centre, cube and target.

    Attributes:
        closed: the gripper should be closed.
        armed: a cube within ``grasp_radius`` closes the gripper.
        offset: cube centre - gripper centre when the gripper closed [m].
    """

    def __init__(self, cfg: GripperConfig) -> None:
        self.cfg = cfg
        self.closed = False
        self.armed = True
        self.offset: NDArray[np.float64] = np.zeros(3)

    def held_object(self, g: ArrayLike) -> NDArray[np.float64]:
        """Where the held cube is taken to be for gripper centre ``g``."""
        return np.asarray(g, dtype=np.float64) + self.offset

    def update(self, g: ArrayLike, b: ArrayLike | None, b_new: bool, y: ArrayLike | None,
               g_at_b: ArrayLike | None = None) -> str | None:
        """Advance the rule with the gripper centre ``g``, the perceived cube ``b`` (None: none
        recent enough), whether ``b`` was perceived after the last change of :attr:`closed`,
        the target ``y`` (None: none recent enough) and the gripper centre at the time ``b``
        was perceived (None: unknown; no slip check).

        Returns:
            why :attr:`closed` changed, or None when it did not.
        """
        cfg = self.cfg
        g = np.asarray(g, dtype=np.float64)
        if not self.closed:
            if b is None:
                return None
            b = np.asarray(b, dtype=np.float64)
            d = float(np.linalg.norm(b - g))
            if not self.armed:
                if not b_new:
                    return None
                at_target = y is not None and float(np.linalg.norm(b - np.asarray(y, dtype=np.float64))) \
                    <= cfg.success_tolerance
                self.armed = d > cfg.grasp_radius and not at_target
                return None
            if d <= cfg.grasp_radius:
                self.closed = True
                self.offset = b - g
                return f"close: gripper centre {d * 1e3:.1f} mm from the cube (grasp_radius {cfg.grasp_radius * 1e3:g} mm)"
            return None
        held = self.held_object(g)
        if b is not None and b_new and g_at_b is not None:
            slip = float(np.linalg.norm(np.asarray(b, dtype=np.float64) - self.held_object(g_at_b)))
            if slip > cfg.slip_distance:
                self.closed = self.armed = False
                return f"open: the cube is seen {slip * 1e3:.0f} mm from the grip (slip_distance " \
                       f"{cfg.slip_distance * 1e3:g} mm): grasp lost"
        if y is not None:
            d = float(np.linalg.norm(held - np.asarray(y, dtype=np.float64)))
            if d <= cfg.success_tolerance:
                self.closed = self.armed = False
                return f"open: held cube {d * 1e3:.1f} mm from the target (success_tolerance " \
                       f"{cfg.success_tolerance * 1e3:g} mm)"
        return None


class GraspWait:
    """The policy's side of the grasp rule on a cell: hold still while the gripper closes.

    In the environment the gripper closes *inside* the control step that brings the gripper
    centre within ``grasp_radius`` of the cube, so the next state the policy sees is already
    grasped. On a cell ``gripper_node`` closes it after seeing that state (a set_io call, a
    finger motion), while ``policy_node`` answers the same state at once as not grasped: that
    action pushes the open gripper on, and the grasp comes a step late and lower than in
    training. Measured on the cell test's layout (docs/real_cell.md, "The grasp on a cell"):
    the shipped policy placed 0 of 7 runs without this rule, 2 of 5 with it.

    :meth:`update` says whether to withhold the decision on a state: the rule is armed, the
    gripper is not reported closed and the cube is within ``grasp_radius`` (when
    ``gripper_node`` closes). It stops waiting when the grasp is reported or after
    ``timeout`` seconds (then it disarms: the policy acts on, as without the rule), and
    re-arms as :class:`GripperRule` does: once the cube is seen farther than
    ``grasp_radius`` from the gripper centre and not at the target (after a release the
    gripper above the cube on the target must not wait again).
    """

    def __init__(self, grasp_radius: float, success_tolerance: float, timeout: float) -> None:
        if not grasp_radius > 0 or not success_tolerance > 0 or not timeout > 0:
            raise ValueError(f"GraspWait: grasp_radius, success_tolerance and timeout must be > 0, got "
                             f"{grasp_radius}, {success_tolerance}, {timeout}")
        self.grasp_radius, self.success_tolerance, self.timeout = grasp_radius, success_tolerance, timeout
        self.armed = True
        self.since: float | None = None  #: when the current wait began [s, the caller's clock]
        self.timeouts = 0

    def reset(self) -> None:
        """A new episode (a new layout): armed, not waiting."""
        self.armed, self.since = True, None

    def update(self, g: ArrayLike, b: ArrayLike, y: ArrayLike, grasped: bool, now: float) -> bool:
        """True: do not decide on this state yet (the gripper is closing).

        Args:
            g: gripper centre of the state; b: the object position of the state (not
                grasped: the perceived cube); y: the target; grasped: the grasp source
                reports the gripper closed; now: a monotonic time [s].
        """
        if grasped:
            self.armed, self.since = False, None
            return False
        b = np.asarray(b, dtype=np.float64)
        d = float(np.linalg.norm(b - np.asarray(g, dtype=np.float64)))
        if not self.armed:
            at_target = float(np.linalg.norm(b - np.asarray(y, dtype=np.float64))) <= self.success_tolerance
            self.armed = d > self.grasp_radius and not at_target
            return False
        if d > self.grasp_radius:
            self.since = None
            return False
        if self.since is None:
            self.since = now
        if now - self.since > self.timeout:
            self.armed, self.since = False, None
            self.timeouts += 1
            return False
        return True
