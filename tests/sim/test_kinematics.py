"""Forward kinematics vs the UR5 DH table and vs pybullet; IK; URDF joint definitions."""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from ur5_sim_bridge.envs import kinematics as kin
from ur5_sim_bridge.envs.assets import ROBOT_URDF, write_robot_urdf

# The UR5 DH table of the issue, written out again on purpose (independent reference).
D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]


def reference_dh(q: np.ndarray) -> np.ndarray:
    """Naive standard-DH product T = prod Rz(q) Tz(d) Tx(a) Rx(alpha)."""
    t = np.eye(4)
    for i in range(6):
        rz = np.eye(4)
        rz[:2, :2] = [[np.cos(q[i]), -np.sin(q[i])], [np.sin(q[i]), np.cos(q[i])]]
        tz = np.eye(4)
        tz[2, 3] = D[i]
        tx = np.eye(4)
        tx[0, 3] = A[i]
        rx = np.eye(4)
        rx[1:3, 1:3] = [[np.cos(ALPHA[i]), -np.sin(ALPHA[i])], [np.sin(ALPHA[i]), np.cos(ALPHA[i])]]
        t = t @ rz @ tz @ tx @ rx
    return t


RNG_QS = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(50, 6))


def test_fk_dh_matches_dh_table() -> None:
    for q in RNG_QS:
        np.testing.assert_allclose(kin.fk_dh(q), reference_dh(q), atol=1e-12)


def test_fk_flange_is_dh_in_base_link() -> None:
    rz_pi = np.diag([-1.0, -1.0, 1.0, 1.0])
    for q in RNG_QS[:10]:
        np.testing.assert_allclose(kin.fk_flange(q), rz_pi @ reference_dh(q), atol=1e-12)


def test_fk_zero_pose_by_hand() -> None:
    # At q = 0 the arm is stretched along -x of the DH base = +x of base_link.
    t = kin.fk_flange(np.zeros(6))
    np.testing.assert_allclose(t[:3, 3], [0.425 + 0.39225, 0.10915 + 0.0823, 0.089159 - 0.09465], atol=1e-12)


def test_home_is_tool_down_above_table() -> None:
    t = kin.fk_tcp(kin.HOME_Q)
    np.testing.assert_allclose(t[:3, 2], [0.0, 0.0, -1.0], atol=2e-3)
    assert 0.2 < t[2, 3] < 0.35
    assert t[0, 3] > 0.3  # in front of the robot


def test_gripper_centre_closed_form_equals_chain() -> None:
    for q in RNG_QS:
        np.testing.assert_allclose(kin.gripper_centre(q), kin.fk_tcp(q)[:3, 3], atol=1e-12)
    np.testing.assert_allclose(
        kin.gripper_centre(RNG_QS[0], tcp_offset=0.0), kin.fk_flange(RNG_QS[0])[:3, 3], atol=1e-12
    )


def test_fk_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match="shape"):
        kin.fk_flange(np.zeros(5))


def test_fk_matches_pybullet_link_states() -> None:
    """tool0 and tcp link states of the robot URDF (loaded unmerged) equal fk_flange / gripper_centre."""
    cid = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            robot = p.loadURDF(str(write_robot_urdf(Path(tmp))), useFixedBase=True, physicsClientId=cid)
        joints, links = {}, {}
        for j in range(p.getNumJoints(robot, physicsClientId=cid)):
            info = p.getJointInfo(robot, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j

        def pose(link: int) -> np.ndarray:
            st = p.getLinkState(robot, link, computeForwardKinematics=True, physicsClientId=cid)
            t = np.eye(4)
            t[:3, :3] = np.reshape(p.getMatrixFromQuaternion(st[5]), (3, 3))
            t[:3, 3] = st[4]
            return t

        for q in RNG_QS[:20]:
            for name, v in zip(kin.JOINT_NAMES, q):
                p.resetJointState(robot, joints[name], v, physicsClientId=cid)
            np.testing.assert_allclose(pose(links["tool0"]), kin.fk_flange(q), atol=1e-6)
            np.testing.assert_allclose(pose(links["tcp"])[:3, 3], kin.gripper_centre(q), atol=1e-6)
            # base = base_link rotated by pi: there the flange pose is the plain DH product.
            np.testing.assert_allclose(np.linalg.inv(pose(links["base"])) @ pose(links["tool0"]),
                                       reference_dh(q), atol=1e-6)
    finally:
        p.disconnect(physicsClientId=cid)


def test_fk_matches_env_robot(grasp_env) -> None:  # type: ignore[no-untyped-def]
    """The env's (link-merged) robot: flange from pybullet's wrist_3 frame equals fk_flange."""
    scene = grasp_env._scene
    grasp_env.reset(seed=0)
    try:
        for q in RNG_QS[:10]:
            scene.set_arm_positions(q)
            np.testing.assert_allclose(scene.flange_pose(), kin.fk_flange(q), atol=1e-6)
    finally:
        grasp_env.reset(seed=0)


def test_jacobian_matches_finite_differences() -> None:
    q = RNG_QS[3]
    jac = kin.jacobian_tcp(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        dp = (kin.gripper_centre(q + dq) - kin.gripper_centre(q - dq)) / (2 * eps)
        np.testing.assert_allclose(jac[:3, i], dp, atol=1e-6)


def test_ik_round_trip_over_workspace() -> None:
    rot = kin.tool_down_rotation(-np.pi / 2)
    rng = np.random.default_rng(1)
    for _ in range(20):
        target = np.array([rng.uniform(0.33, 0.62), rng.uniform(-0.08, 0.3), rng.uniform(0.02, 0.25)])
        q, ok = kin.ik_tcp(target, rot, kin.HOME_Q)
        assert ok
        t = kin.fk_tcp(q)
        np.testing.assert_allclose(t[:3, 3], target, atol=1e-5)
        np.testing.assert_allclose(t[:3, :3], rot, atol=1e-4)


def test_urdf_joints_match_ur_driver() -> None:
    root = ET.parse(ROBOT_URDF).getroot()
    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in revolute] == list(kin.JOINT_NAMES)
    for joint in revolute:
        lim = joint.find("limit")
        assert lim is not None
        bound = np.pi if joint.get("name") == "elbow_joint" else 2 * np.pi
        assert float(lim.get("lower", "nan")) == pytest.approx(-bound)
        assert float(lim.get("upper", "nan")) == pytest.approx(bound)
        assert float(lim.get("velocity", "nan")) == pytest.approx(np.pi)
    np.testing.assert_allclose(kin.JOINT_UPPER, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3)


def test_urdf_tcp_offset_matches_kinematics() -> None:
    root = ET.parse(ROBOT_URDF).getroot()
    tcp = next(j for j in root.iter("joint") if j.get("name") == "tcp_fixed_joint")
    origin = tcp.find("origin")
    assert origin is not None
    xyz = [float(v) for v in origin.get("xyz", "").split()]
    assert xyz == pytest.approx([0.0, 0.0, kin.TCP_OFFSET])


def test_gripper_centre_torch_equals_numpy_and_its_gradient_the_jacobian() -> None:
    """The torch closed form equals the numpy DH chain, and its derivative in q equals the
    position rows of the geometric Jacobian (an independent construction)."""
    import torch

    qs = torch.as_tensor(np.stack(RNG_QS), dtype=torch.float64)
    g = kin.gripper_centre_torch(qs)
    for q, gi in zip(RNG_QS, g):
        np.testing.assert_allclose(gi.numpy(), kin.fk_tcp(q)[:3, 3], atol=1e-12)
    jac = torch.autograd.functional.jacobian(kin.gripper_centre_torch, qs[0])
    np.testing.assert_allclose(jac.numpy(), kin.jacobian_tcp(RNG_QS[0])[:3], atol=1e-10)


def test_predicted_gripper_offsets_is_where_the_commanded_target_puts_the_gripper() -> None:
    import torch

    from ur5_sim_bridge.envs.task import build_observation, predicted_gripper_offsets

    rng = np.random.default_rng(5)
    obs, acts, want = [], [], []
    for q in RNG_QS[:4]:
        b, y, a = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-1.5, 1.5, 6)
        obs.append(build_observation(q, kin.gripper_centre(q), b, y))
        acts.append(a)
        g_next = kin.fk_tcp(q + 0.12 * np.clip(a, -1, 1))[:3, 3]
        want.append(np.r_[g_next - b, g_next - y])
    out = predicted_gripper_offsets(torch.as_tensor(np.stack(obs), dtype=torch.float64),
                                    torch.as_tensor(np.stack(acts)))
    np.testing.assert_allclose(out.numpy(), np.stack(want), atol=2e-6)  # the state is float32


def test_rpy_transform_is_pybullets_euler_convention() -> None:
    rng = np.random.default_rng(8)
    for _ in range(5):
        pose = rng.uniform(-3.0, 3.0, size=6)
        T = kin.rpy_transform(pose)
        R = np.asarray(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(pose[3:].tolist()))).reshape(3, 3)
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], pose[:3])


def test_gripper_centre_in_marker_lands_on_the_tcp() -> None:
    """The marker frame on the flange at the mount, plus the offset in that frame, is the
    gripper centre (reference: ``fk_tcp``, the DH chain with the TCP offset)."""
    from ur5_sim_bridge.envs.config import EnvConfig

    mount = EnvConfig().gripper_marker_mount
    off = kin.gripper_centre_in_marker(mount)
    for q in (kin.HOME_Q, kin.HOME_Q + np.array([0.3, -0.2, 0.4, 0.5, -0.6, 1.1])):
        T_marker = kin.fk_flange(q) @ kin.rpy_transform(mount)
        np.testing.assert_allclose(T_marker[:3, :3] @ off + T_marker[:3, 3], kin.fk_tcp(q)[:3, 3], atol=1e-12)
