"""Safety clamp of the policy's joint increments (pure numpy, no ROS).

The UR driver's ``/forward_position_controller`` moves "as fast as possible, with no
command limits", so every command the policy node sends passes through
:func:`clamp_increment` first:

0. the measured state itself: a joint more than ``limit_tolerance`` outside its limits
   raises :class:`StateOutsideLimitsError` (no command: a policy trained inside the limits
   is out of its data there, and no target can be both one step away and inside the
   limits; the operator jogs the arm back). Within the tolerance (a controller's
   overshoot) the state is taken at the limit for the next two rules;
1. per-joint increment ``|delta_i| <= max_delta_i`` (the env's per-step maximum),
2. joint position limits ``lower <= q + delta <= upper``,
3. a workspace box for the gripper centre (UR5 forward kinematics): the increment is
   shortened along its own direction until the gripper stays in the box (or, if it is
   already outside, until it gets no further out).

So every target lies inside the joint limits and at most ``max_delta + limit_tolerance``
from the measured state (property-tested over random states up to 1.3x the limits).

:func:`trajectory_duration` gives the ``time_from_start`` of a trajectory point so the
fastest joint stays under the velocity limit; :class:`PositionStreamer` does the same for
the forward position controller, as a stream of setpoints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ClampResult", "PositionStreamer", "SafetyLimits", "StateOutsideLimitsError", "box_violation",
           "clamp_increment", "trajectory_duration"]


class StateOutsideLimitsError(ValueError):
    """The measured joint state is further outside the joint limits than the tolerance."""


@dataclass(frozen=True)
class SafetyLimits:
    """Limits applied to every command.

    Attributes:
        max_delta: per-joint maximum increment per control step [rad], shape (6,).
        lower: joint lower limits [rad], shape (6,).
        upper: joint upper limits [rad], shape (6,).
        workspace_min: lower corner of the gripper-centre box in base_link [m], shape (3,).
        workspace_max: upper corner of the box [m], shape (3,).
        bisection_steps: iterations of the workspace line search (precision 2**-n).
        limit_tolerance: how far [rad] a measured joint may lie outside its limits and
            still be commanded (taken at the limit); beyond it no command is computed.
    """

    max_delta: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    workspace_min: NDArray[np.float64] = field(default_factory=lambda: np.full(3, -np.inf))
    workspace_max: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.inf))
    bisection_steps: int = 20
    limit_tolerance: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite(self.limit_tolerance) and self.limit_tolerance >= 0):
            raise ValueError(f"limit_tolerance must be a finite number >= 0, got {self.limit_tolerance!r}")
        for name in ("max_delta", "lower", "upper", "workspace_min", "workspace_max"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64).ravel())
        if self.max_delta.shape != self.lower.shape or self.lower.shape != self.upper.shape:
            raise ValueError("max_delta, lower and upper must have the same shape")
        if np.any(self.max_delta < 0) or np.any(self.lower > self.upper):
            raise ValueError("max_delta must be >= 0 and lower <= upper")
        if self.workspace_min.shape != (3,) or self.workspace_max.shape != (3,):
            raise ValueError("workspace_min/max must have 3 elements")
        if np.any(self.workspace_min > self.workspace_max):
            raise ValueError("workspace_min must be <= workspace_max")


@dataclass(frozen=True)
class ClampResult:
    """Outcome of :func:`clamp_increment`.

    Attributes:
        delta: safe increment [rad].
        target: ``q + delta`` [rad].
        clamped: names of the limits that changed the increment
            (subset of ``("step", "joint_limits", "workspace")``).
    """

    delta: NDArray[np.float64]
    target: NDArray[np.float64]
    clamped: tuple[str, ...]


def box_violation(x: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> float:
    """Euclidean distance from point ``x`` to the axis-aligned box ``[lo, hi]`` (0 inside)."""
    xa = np.asarray(x, dtype=np.float64)
    below = np.maximum(np.asarray(lo) - xa, 0.0)
    above = np.maximum(xa - np.asarray(hi), 0.0)
    return float(np.linalg.norm(below + above))


def clamp_increment(
    q: ArrayLike,
    delta: ArrayLike,
    limits: SafetyLimits,
    fk: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
    g_current: ArrayLike | None = None,
) -> ClampResult:
    """Clamp a joint increment to the step, joint and workspace limits.

    Args:
        q: current joint positions [rad].
        delta: requested increment [rad].
        limits: the limits.
        fk: gripper-centre forward kinematics ``q -> (3,)``; None skips the workspace box.
        g_current: ``fk(q)`` if the caller has it already (saves one evaluation).

    Returns:
        The safe increment and target, and which limits were active.

    Raises:
        ValueError: ``q`` or ``delta`` has the wrong shape or is not finite.
        StateOutsideLimitsError: ``q`` is more than ``limit_tolerance`` outside the limits.
    """
    qa = np.asarray(q, dtype=np.float64).ravel()
    da = np.asarray(delta, dtype=np.float64).ravel()
    if qa.shape != limits.lower.shape or da.shape != qa.shape:
        raise ValueError(f"q {qa.shape} and delta {da.shape} must match limits {limits.lower.shape}")
    if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(da))):
        raise ValueError("q and delta must be finite")
    outside = np.maximum(limits.lower - qa, 0.0) + np.maximum(qa - limits.upper, 0.0)
    if np.any(outside > limits.limit_tolerance):
        bad = ", ".join(f"joint {i}: {qa[i]:+.4f} rad outside [{limits.lower[i]:+.4f}, {limits.upper[i]:+.4f}]"
                        for i in np.flatnonzero(outside > limits.limit_tolerance))
        raise StateOutsideLimitsError(f"state outside the joint limits by more than "
                                      f"{limits.limit_tolerance} rad ({bad}); jog the arm back")
    qa_measured = qa
    qa = np.clip(qa, limits.lower, limits.upper)  # within the tolerance: at the limit
    clamped: list[str] = []
    d = np.clip(da, -limits.max_delta, limits.max_delta)
    if np.any(d != da):
        clamped.append("step")
    # target = q + d exactly as the env computes it (no round trip through target - q).
    target = np.clip(qa + d, limits.lower, limits.upper)
    if np.any(target != qa + d) or np.any(qa != qa_measured):
        clamped.append("joint_limits")
    if fk is not None and (np.isfinite(limits.workspace_min).any() or np.isfinite(limits.workspace_max).any()):
        lo, hi = limits.workspace_min, limits.workspace_max
        g0 = fk(qa) if g_current is None or np.any(qa != qa_measured) else g_current
        v0 = box_violation(g0, lo, hi)
        step = target - qa

        def ok(s: float) -> bool:
            return box_violation(fk(qa + s * step), lo, hi) <= v0 + 1e-12

        if not ok(1.0):
            s_ok, s_bad = 0.0, 1.0
            for _ in range(limits.bisection_steps):
                mid = 0.5 * (s_ok + s_bad)
                if ok(mid):
                    s_ok = mid
                else:
                    s_bad = mid
            target = qa + s_ok * step
            clamped.append("workspace")
    return ClampResult(delta=target - qa_measured, target=target, clamped=tuple(clamped))


def trajectory_duration(
    delta: ArrayLike, velocity_limit: float, velocity_scale: float = 1.0, min_duration: float = 0.0
) -> float:
    """``time_from_start`` [s] so that the largest joint move respects the velocity limit.

    ``t = max(min_duration, max_i |delta_i| / (velocity_limit * velocity_scale))``.
    """
    if velocity_limit <= 0 or not 0 < velocity_scale <= 1:
        raise ValueError("velocity_limit must be > 0 and velocity_scale in (0, 1]")
    peak = float(np.max(np.abs(np.asarray(delta, dtype=np.float64)))) if np.size(delta) else 0.0
    return max(float(min_duration), peak / (velocity_limit * velocity_scale))


class PositionStreamer:
    """Velocity-limited setpoints for a position-streaming controller (pure, no ROS).

    The UR driver's ``forward_position_controller`` takes every message as the next servo
    setpoint with no interpolation and no limits: a policy target 0.12 rad away sent as one
    message is a jump the arm tries to make in one control cycle. The node instead calls
    :meth:`next` at ``rate`` Hz: the setpoint moves from where the stream stands towards the
    latest target along a straight line in joint space, the fastest joint at
    ``velocity_limit * velocity_scale`` at most, and stops at the target (the controller
    holds the last setpoint). :meth:`stop` ends the stream where it stands (a closed gate:
    nothing more is sent, the arm holds).

    A new stream starts from the last setpoint sent when that is within ``resume_tolerance``
    of the measured joints (one continuous motion across decisions), else from the
    measured joints (the arm was moved by something else, e.g. the pendant).
    """

    def __init__(self, rate: float, velocity_limit: float, velocity_scale: float = 1.0,
                 resume_tolerance: float = 0.05) -> None:
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"rate: must be a positive number of Hz, got {rate!r}")
        trajectory_duration(np.zeros(1), velocity_limit, velocity_scale)  # validates both
        if not (np.isfinite(resume_tolerance) and resume_tolerance >= 0):
            raise ValueError(f"resume_tolerance: must be >= 0, got {resume_tolerance!r}")
        self.step = float(velocity_limit) * float(velocity_scale) / float(rate)  # rad per setpoint
        self.resume_tolerance = float(resume_tolerance)
        self._setpoint: NDArray[np.float64] | None = None  # last one sent
        self._target: NDArray[np.float64] | None = None

    @property
    def active(self) -> bool:
        """A target is set and not yet reached."""
        return self._target is not None

    def set_target(self, target: ArrayLike, measured: ArrayLike) -> None:
        """Stream towards ``target`` (absolute joint positions, already clamped)."""
        tgt = np.asarray(target, dtype=np.float64).reshape(-1)
        q = np.asarray(measured, dtype=np.float64).reshape(-1)
        if tgt.shape != q.shape or not (np.all(np.isfinite(tgt)) and np.all(np.isfinite(q))):
            raise ValueError("target / measured: finite joint vectors of the same length expected")
        last = self._setpoint
        if last is None or last.shape != q.shape or float(np.max(np.abs(last - q))) > self.resume_tolerance:
            self._setpoint = q.copy()
        self._target = tgt

    def next(self) -> NDArray[np.float64] | None:
        """The next setpoint to send, or None (no target, or the target was sent)."""
        if self._target is None or self._setpoint is None:
            return None
        gap = self._target - self._setpoint
        peak = float(np.max(np.abs(gap))) if gap.size else 0.0
        if peak <= self.step:
            self._setpoint = self._target.copy()
            self._target = None
        else:
            self._setpoint = self._setpoint + gap * (self.step / peak)
        return self._setpoint.copy()

    def stop(self) -> None:
        """End the stream at the last setpoint sent."""
        self._target = None
