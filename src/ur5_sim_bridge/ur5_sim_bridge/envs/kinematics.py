"""UR5 kinematics in pure numpy (no pybullet, no ROS).

Frames
------
* ``base_link``: the ROS (ros-industrial ``ur_description``) base frame of the UR5, the
  frame every position in this package is expressed in. z up, the arm reaches along +x at
  q = 0.
* ``base``: the UR controller / Denavit-Hartenberg base frame. ``base`` is ``base_link``
  rotated by pi about z (``T_BASELINK_BASE``), exactly as in ``ur_description``.
* ``tool0``: the tool flange, identical to the DH frame 6 (z out of the flange).
* ``tcp``: the gripper centre, ``TCP_OFFSET`` metres along tool0's z axis (between the
  finger pads of the RG2-like gripper in ``assets/ur5_rg2.urdf``).

``fk_dh`` is the plain DH product (UR5 parameters, standard DH convention), ``fk_flange``
the same pose expressed in ``base_link``; ``gripper_centre`` is what the policy sees as
``g`` in the observation of Section 4.2 of the paper, so the ROS policy node computes it
from ``/joint_states`` with this module.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "FINGERTIP_BELOW_CENTRE",
    "GRIPPER_HALF_XY_HOLDING",
    "GRIPPER_HALF_XY_OPEN",
    "HOME_Q",
    "JOINT_LOWER",
    "JOINT_NAMES",
    "JOINT_UPPER",
    "JOINT_VELOCITY_LIMIT",
    "TCP_OFFSET",
    "T_BASELINK_BASE",
    "fk_dh",
    "fk_flange",
    "fk_tcp",
    "gripper_centre",
    "gripper_centre_in_marker",
    "gripper_centre_torch",
    "ik_tcp",
    "jacobian_tcp",
    "rpy_matrix",
    "rpy_transform",
    "tool_down_rotation",
]

#: UR5 standard DH parameters (Universal Robots, "DH parameters for calculations of
#: kinematics and dynamics").
DH_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
DH_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])

#: Joint names in the order of the Universal Robots ROS 2 driver.
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: Position limits of the UR driver: +-2 pi, elbow +-pi.
JOINT_UPPER = np.array([2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
JOINT_LOWER = -JOINT_UPPER
#: Velocity limit of every UR5 joint [rad/s].
JOINT_VELOCITY_LIMIT = np.pi

#: Default initial pose: tool pointing straight down above the table, on the same side as
#: the UR driver's home [0, -1.57, 0, -1.57, 0, 0] (shoulder pan 0). Gripper centre at
#: about (0.487, 0.109, 0.264) in base_link.
HOME_Q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])

#: Distance from the tool flange (tool0) to the gripper centre along tool0's z [m]; must
#: equal the ``tcp`` link offset in ``assets/ur5_rg2.urdf`` (tested).
TCP_OFFSET = 0.168
#: How far the open fingertips reach below the gripper centre [m] (the gripper pointing
#: down): a table contact happens with the gripper centre about this high above the table
#: (measured: contacts at a centre height of 10.5-13.1 mm, none below 13.7 mm without one).
FINGERTIP_BELOW_CENTRE = 0.012

#: Half-extents (base x, base y) [m] of the gripper's footprint with the tool pointing down
#: at the home yaw (the fingers close along base x): open fingers, and closed on the cube.
#: The scripted expert's obstacle sweep and the obstacle term of the actor's lookahead model
#: (``task.lookahead_model_contact``) use them.
GRIPPER_HALF_XY_OPEN = (0.0545, 0.0225)
GRIPPER_HALF_XY_HOLDING = (0.0475, 0.0225)

#: base_link -> base (DH base frame): rotation by pi about z.
T_BASELINK_BASE = np.diag([-1.0, -1.0, 1.0, 1.0])


def _as_q(q: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (6,):
        raise ValueError(f"joint vector must have shape (6,), got {arr.shape}")
    return arr


_CA = np.cos(DH_ALPHA)
_SA = np.sin(DH_ALPHA)


def _dh_links(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The six DH link transforms Rz(q) Tz(d) Tx(a) Rx(alpha), shape (6, 4, 4)."""
    ct, st = np.cos(q), np.sin(q)
    m = np.zeros((6, 4, 4))
    m[:, 0, 0] = ct
    m[:, 0, 1] = -st * _CA
    m[:, 0, 2] = st * _SA
    m[:, 0, 3] = DH_A * ct
    m[:, 1, 0] = st
    m[:, 1, 1] = ct * _CA
    m[:, 1, 2] = -ct * _SA
    m[:, 1, 3] = DH_A * st
    m[:, 2, 1] = _SA
    m[:, 2, 2] = _CA
    m[:, 2, 3] = DH_D
    m[:, 3, 3] = 1.0
    return m


def _dh_frames(q: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Frames 0..6 of the DH chain in the DH base frame (frame 0 = identity)."""
    links = _dh_links(q)
    frames = [np.eye(4)]
    t = frames[0]
    for i in range(6):
        t = t @ links[i]
        frames.append(t)
    return frames


def fk_dh(q: ArrayLike) -> NDArray[np.float64]:
    """Tool flange pose in the DH ``base`` frame: T = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    links = _dh_links(_as_q(q))
    return links[0] @ links[1] @ links[2] @ links[3] @ links[4] @ links[5]


def fk_flange(q: ArrayLike) -> NDArray[np.float64]:
    """Tool flange (``tool0``) pose in ``base_link`` as a 4x4 homogeneous matrix."""
    return T_BASELINK_BASE @ fk_dh(q)


def fk_tcp(q: ArrayLike, tcp_offset: float = TCP_OFFSET) -> NDArray[np.float64]:
    """Gripper-centre (TCP) pose in ``base_link``: ``fk_flange(q)`` shifted along tool z."""
    t = fk_flange(q)
    t[:3, 3] = t[:3, 3] + tcp_offset * t[:3, 2]
    return t


def _gripper_centre_terms(q1: Any, q2: Any, q3: Any, q4: Any, q5: Any, cos: Any, sin: Any,
                          tcp_offset: float) -> tuple[Any, Any, Any]:
    """The expanded DH product of the gripper centre in ``base_link`` as ``(x, y, z)``, for
    scalars (``math``) or tensors (``torch``): the one closed form both front ends use."""
    c1, s1 = cos(q1), sin(q1)
    c5, s5 = cos(q5), sin(q5)
    q23 = q2 + q3
    q234 = q23 + q4
    c234, s234 = cos(q234), sin(q234)
    d1, d4, d5, d6 = float(DH_D[0]), float(DH_D[3]), float(DH_D[4]), float(DH_D[5])
    a2, a3 = float(DH_A[1]), float(DH_A[2])
    length = d6 + tcp_offset
    r = a2 * cos(q2) + a3 * cos(q23) + d5 * s234 - length * s5 * c234
    lateral = d4 + length * c5
    px = c1 * r + s1 * lateral
    py = s1 * r - c1 * lateral
    pz = d1 + a2 * sin(q2) + a3 * sin(q23) - d5 * c234 - length * s5 * s234
    # base (DH) -> base_link: rotation by pi about z.
    return -px, -py, pz


def gripper_centre(q: ArrayLike, tcp_offset: float = TCP_OFFSET) -> NDArray[np.float64]:
    """Gripper centre ``g`` of the observation (Section 4.2) in ``base_link``, shape (3,).

    Closed form of ``fk_tcp(q)[:3, 3]`` (the DH product expanded; equal to it to rounding,
    tested), about 10x faster than the matrix chain.
    """
    qa = _as_q(q)
    q1, q2, q3, q4, q5 = (float(v) for v in qa[:5])
    return np.array(_gripper_centre_terms(q1, q2, q3, q4, q5, math.cos, math.sin, tcp_offset))


def gripper_centre_torch(q: Any, tcp_offset: float = TCP_OFFSET) -> Any:
    """:func:`gripper_centre` for a torch tensor of joint vectors ``(..., 6)`` -> ``(..., 3)``
    (same closed form; differentiable; dtype of ``q``). torch is imported only here."""
    import torch

    x, y, z = _gripper_centre_terms(q[..., 0], q[..., 1], q[..., 2], q[..., 3], q[..., 4], torch.cos, torch.sin,
                                    tcp_offset)
    return torch.stack([x, y, z], dim=-1)


def jacobian_tcp(q: ArrayLike, tcp_offset: float = TCP_OFFSET) -> NDArray[np.float64]:
    """Geometric Jacobian (6x6, rows: linear then angular velocity) of the TCP in base_link."""
    qa = _as_q(q)
    frames = [T_BASELINK_BASE @ f for f in _dh_frames(qa)]
    tip = frames[-1][:3, 3] + tcp_offset * frames[-1][:3, 2]
    jac = np.zeros((6, 6))
    for i in range(6):
        z = frames[i][:3, 2]
        jac[:3, i] = np.cross(z, tip - frames[i][:3, 3])
        jac[3:, i] = z
    return jac


def rpy_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw (fixed axes x, y, z) as a rotation: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=np.float64).reshape(3))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_transform(pose: ArrayLike) -> NDArray[np.float64]:
    """4x4 transform of ``(x, y, z, roll, pitch, yaw)``: rotation :func:`rpy_matrix` (the URDF /
    pybullet convention), then the translation."""
    v = np.asarray(pose, dtype=np.float64).reshape(6)
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(v[3:])
    T[:3, 3] = v[:3]
    return T


def gripper_centre_in_marker(mount: ArrayLike, tcp_offset: float = TCP_OFFSET) -> NDArray[np.float64]:
    """The gripper centre in the frame of a marker mounted on the gripper at ``mount``
    (``EnvConfig.gripper_marker_mount``: the marker frame in tool0, :func:`rpy_transform`):
    what ``policy_node``'s ``gripper_marker_offset`` adds to the marker's pose."""
    T = rpy_transform(mount)
    return T[:3, :3].T @ (np.array([0.0, 0.0, tcp_offset]) - T[:3, 3])


def tool_down_rotation(yaw: float) -> NDArray[np.float64]:
    """Rotation of a tool pointing straight down (tool z = -z) with tool x at angle ``yaw``.

    ``yaw`` is measured about +z of base_link from +x. At ``HOME_Q`` the tool x axis points
    along -y, i.e. ``yaw = -pi/2``.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    x = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def _rotation_error(r_target: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Axis-angle vector w with exp([w]) r = r_target (small-angle safe)."""
    r_err = r_target @ r.T
    cos_angle = np.clip((np.trace(r_err) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos_angle))
    vee = np.array([r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0], r_err[1, 0] - r_err[0, 1]])
    if angle < 1e-9:
        return 0.5 * vee
    if np.pi - angle < 1e-6:
        # 180 degrees: take the axis from the symmetric part.
        axis = np.sqrt(np.maximum((np.diag(r_err) + 1.0) / 2.0, 0.0))
        return angle * axis
    return angle / (2.0 * np.sin(angle)) * vee


def ik_tcp(
    position: ArrayLike,
    rotation: ArrayLike | None,
    q_seed: ArrayLike,
    tcp_offset: float = TCP_OFFSET,
    max_iterations: int = 100,
    tolerance: float = 1e-5,
    damping: float = 1e-3,
) -> tuple[NDArray[np.float64], bool]:
    """Damped-least-squares inverse kinematics of the TCP, seeded at ``q_seed``.

    Args:
        position: desired TCP position in base_link, shape (3,).
        rotation: desired TCP rotation (3x3) or None for position only.
        q_seed: start configuration; the solution stays on the seed's IK branch.
        tcp_offset: TCP distance from the flange.
        max_iterations: Newton iterations.
        tolerance: stop when the position error [m] (and rotation error [rad]) is below it.
        damping: DLS damping factor lambda.

    Returns:
        (q, converged): joint vector clipped to the joint limits and whether the error
        dropped below ``tolerance``.
    """
    p_target = np.asarray(position, dtype=np.float64).reshape(3)
    r_target = None if rotation is None else np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    q = _as_q(q_seed).copy()
    lam2 = damping**2
    for _ in range(max_iterations):
        t = fk_tcp(q, tcp_offset)
        e_pos = p_target - t[:3, 3]
        jac = jacobian_tcp(q, tcp_offset)
        if r_target is None:
            err = e_pos
            jac = jac[:3]
            done = float(np.linalg.norm(e_pos)) < tolerance
        else:
            e_rot = _rotation_error(r_target, t[:3, :3])
            err = np.concatenate([e_pos, e_rot])
            done = float(np.linalg.norm(e_pos)) < tolerance and float(np.linalg.norm(e_rot)) < tolerance
        if done:
            return np.clip(q, JOINT_LOWER, JOINT_UPPER), True
        jjt = jac @ jac.T + lam2 * np.eye(jac.shape[0])
        dq = jac.T @ np.linalg.solve(jjt, err)
        # Limit the Newton step so the linearisation stays valid far from the solution.
        norm = float(np.max(np.abs(dq)))
        if norm > 0.5:
            dq *= 0.5 / norm
        q = q + dq
    t = fk_tcp(q, tcp_offset)
    ok = float(np.linalg.norm(p_target - t[:3, 3])) < 10 * tolerance
    if r_target is not None:
        ok = ok and float(np.linalg.norm(_rotation_error(r_target, t[:3, :3]))) < 10 * tolerance
    return np.clip(q, JOINT_LOWER, JOINT_UPPER), ok
