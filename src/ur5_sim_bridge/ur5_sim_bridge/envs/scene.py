"""The pybullet world: UR5 + RG2-like gripper, table, marked cube, target, obstacles, camera.

``Scene`` owns one DIRECT physics client and only does physics/rendering; the task logic
(grasp state machine, reward, episodes) lives in ``grasp_env.py``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import sys
import tempfile
import weakref
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from klsac_common.geometry import rotation_to_quaternion

from . import assets
from .camera import (
    RGBDFrame,
    depth_buffer_to_mm,
    intrinsics,
    look_at,
    opengl_projection,
    opengl_view,
)
from .config import EnvConfig
from .kinematics import JOINT_NAMES, rpy_transform
from .randomization import camera_delta_transform

__all__ = ["Scene"]

#: Torque limits of the UR5 joints [N m] (URDF effort), scaled by ``arm_torque_scale``.
_ARM_EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
#: Gains of pybullet's POSITION_CONTROL motors. With per-substep interpolated targets and
#: 10x the URDF torques the joints end a control step within 1e-3 rad of the target.
_POSITION_GAIN = 1.0
_VELOCITY_GAIN = 1.0
#: Fraction of the calibration tile covered by the black marker square.
_CALIB_MARKER_FRACTION = 0.8
_CALIB_TILE_THICKNESS = 0.002
_CUBE_COLOUR = (200, 60, 40)
_TABLE_RGBA = (0.72, 0.62, 0.48, 1.0)
_TARGET_RGBA = (0.3, 0.8, 0.35, 1.0)
_OBSTACLE_RGBA = ((0.2, 0.35, 0.8, 1.0), (0.85, 0.7, 0.15, 1.0))
_PARKED = (5.0, 5.0, -5.0)
#: wrist_3_link -> tool0 (URDF joint wrist_3_link-tool0_fixed_joint: xyz 0 0.0823 0, rpy -pi/2 0 0).
_T_WRIST3_TOOL0 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0823],
                            [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence output that C code writes to file descriptor 1."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no usable stdout: nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _release(client_id: int, tmp: Path) -> None:
    try:
        p.disconnect(physicsClientId=client_id)
    except p.error:
        pass
    shutil.rmtree(tmp, ignore_errors=True)


class BulletHandle:
    """pybullet's module functions bound to one DIRECT physics client.

    Like ``pybullet_utils.bullet_client.BulletClient`` but the bound functions are cached,
    so a call costs one ``functools.partial`` (BulletClient inspects on every call, which
    is a measurable share of an env step).
    """

    def __init__(self) -> None:
        self.id: int = p.connect(p.DIRECT)

    def __getattr__(self, name: str) -> Any:
        attr = getattr(p, name)
        if callable(attr):
            attr = functools.partial(attr, physicsClientId=self.id)
        self.__dict__[name] = attr
        return attr


class Scene:
    """pybullet scene of both tasks (obstacles are built only when ``obstacles``)."""

    def __init__(self, cfg: EnvConfig, obstacles: bool) -> None:
        self.cfg = cfg
        tmp = Path(tempfile.mkdtemp(prefix="ur5_sim_"))
        self.client = BulletHandle()
        c = self.client
        # Scratch files (URDF with absolute mesh paths, textures) and the physics client go
        # away with the scene even if close() is never called.
        self._finalizer = weakref.finalize(self, _release, self.client.id, tmp)
        c.setGravity(0.0, 0.0, -9.81)
        c.setTimeStep(cfg.physics_time_step)
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1,
                                    numSolverIterations=cfg.solver_iterations)

        # Table: a box whose top is at table_top_z, large enough for the whole reach.
        h = 0.375
        half = [cfg.table_half_extent, cfg.table_half_extent, h]
        self._table_shapes = (
            c.createCollisionShape(p.GEOM_BOX, halfExtents=half),
            c.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_TABLE_RGBA),
        )
        self._table_z = cfg.table_top_z - h
        self.table = -1

        # Robot at the world origin (world = base_link). Fixed links (base, tool0, rg2_body,
        # tcp) are merged into their parents (8 instead of 12 links, ~13 % less physics
        # time) and pybullet's arm joint-limit constraints are dropped (~10 %): targets are
        # clamped to the limits in the env, so the constraints would never act.
        urdf = assets.write_robot_urdf(tmp, arm_limit_constraints=False)
        with _quiet_stdout():  # the merge logs every link to the C stdout
            self.robot = c.loadURDF(
                str(urdf), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS,
            )
        joint_index = {}
        link_index = {}
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            joint_index[info[1].decode()] = j
            link_index[info[12].decode()] = j
        self.arm_joints = [joint_index[n] for n in JOINT_NAMES]
        self.left_finger = joint_index["rg2_left_finger_joint"]
        self.right_finger = joint_index["rg2_right_finger_joint"]
        self.wrist_3_link = link_index["wrist_3_link"]
        self.link_index = link_index
        for link in (self.left_finger, self.right_finger):
            c.changeDynamics(self.robot, link, lateralFriction=cfg.finger_friction,
                             spinningFriction=0.01, frictionAnchor=1)
        # Follower finger: no motor of its own, driven through the gear constraint.
        c.setJointMotorControl2(self.robot, self.right_finger, p.VELOCITY_CONTROL, force=0.0)
        gear = c.createConstraint(
            self.robot, self.left_finger, self.robot, self.right_finger,
            jointType=p.JOINT_GEAR, jointAxis=[0, 1, 0],
            parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0],
        )
        c.changeConstraint(gear, gearRatio=-1, maxForce=10.0 * cfg.gripper_force, erp=0.2)
        self.open_joint = 0.5 * cfg.gripper_open_width

        # Cube with the ArUco marker on its top face.
        s = cfg.object_size
        cube_tex = assets.write_png(
            tmp / "object_marker.png",
            assets.marker_texture(cfg.aruco_dictionary, cfg.object_marker_id,
                                  cfg.object_marker_size / s, _CUBE_COLOUR),
        )
        self._cube_shapes = self._make_cube_shapes(s)
        self._cube_shapes_by_size: dict[float, tuple[int, int]] = {round(s, 4): self._cube_shapes}
        self._cube_texture = c.loadTexture(str(cube_tex))
        self.cube = -1

        # Target zone: visual-only green disc of radius success_tolerance.
        self.target_marker = c.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=c.createVisualShape(
                p.GEOM_CYLINDER, radius=cfg.success_tolerance, length=0.001, rgbaColor=_TARGET_RGBA),
            basePosition=list(_PARKED),
        )

        # Calibration marker: a thin visual-only tile, marker face at the configured pose.
        tile = cfg.calibration_marker_size / _CALIB_MARKER_FRACTION
        calib_tex = assets.write_png(
            tmp / "calibration_marker.png",
            assets.marker_texture(cfg.aruco_dictionary, cfg.calibration_marker_id,
                                  _CALIB_MARKER_FRACTION, (255, 255, 255)),
        )
        self.calib_pose = np.eye(4)
        yaw = cfg.calibration_marker_yaw
        self.calib_pose[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0],
                                   [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        self.calib_pose[:3, 3] = cfg.calibration_marker_position
        centre = np.asarray(cfg.calibration_marker_position) - [0.0, 0.0, _CALIB_TILE_THICKNESS / 2]
        self.calibration_tile = c.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=c.createVisualShape(
                p.GEOM_MESH, fileName=str(assets.MARKER_CUBE_OBJ),
                meshScale=[tile, tile, _CALIB_TILE_THICKNESS]),
            basePosition=centre.tolist(),
            baseOrientation=c.getQuaternionFromEuler([0.0, 0.0, yaw]),
        )
        c.changeVisualShape(self.calibration_tile, -1, textureUniqueId=c.loadTexture(str(calib_tex)),
                            rgbaColor=[1, 1, 1, 1])

        # The gripper's marker (EnvConfig.observe_camera_gripper): a thin visual-only tile on
        # a bracket of the gripper body, moved with the flange before every rendering.
        self.gripper_tile = -1
        if cfg.observe_camera_gripper:
            gtile = cfg.gripper_marker_size / _CALIB_MARKER_FRACTION
            gtex = assets.write_png(
                tmp / "gripper_marker.png",
                assets.marker_texture(cfg.aruco_dictionary, cfg.gripper_marker_id,
                                      _CALIB_MARKER_FRACTION, (255, 255, 255)),
            )
            self.gripper_tile = c.createMultiBody(
                baseMass=0.0, baseCollisionShapeIndex=-1,
                baseVisualShapeIndex=c.createVisualShape(
                    p.GEOM_MESH, fileName=str(assets.MARKER_CUBE_OBJ),
                    meshScale=[gtile, gtile, _CALIB_TILE_THICKNESS]),
                basePosition=list(_PARKED),
            )
            c.changeVisualShape(self.gripper_tile, -1, textureUniqueId=c.loadTexture(str(gtex)),
                                rgbaColor=[1, 1, 1, 1])
            # tile body frame: the marker frame moved half the tile thickness into the bracket
            self._T_tool0_gripper_tile = rpy_transform(cfg.gripper_marker_mount) @ np.array(
                [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -_CALIB_TILE_THICKNESS / 2], [0, 0, 0, 1.0]])

        # Obstacles: static boxes.
        self._obstacle_shapes: list[tuple[int, int]] = []
        if obstacles:
            ohalf = [0.5 * v for v in cfg.obstacle_size]
            for rgba in _OBSTACLE_RGBA:
                self._obstacle_shapes.append((
                    c.createCollisionShape(p.GEOM_BOX, halfExtents=ohalf),
                    c.createVisualShape(p.GEOM_BOX, halfExtents=ohalf, rgbaColor=rgba),
                ))
        self.obstacles: list[int] = []

        # Camera.
        self.T_base_camera = look_at(cfg.camera_eye, cfg.camera_target, cfg.camera_up)
        self._view = opengl_view(self.T_base_camera)
        # where the frames are rendered from: T_base_camera unless an episode's camera pose
        # error (domain randomisation) moved the camera off the pose the cell believes
        self.T_render_camera = self.T_base_camera.copy()

        # Hot-path bindings.
        self._step = c.stepSimulation
        self._contacts = c.getContactPoints
        self._motor_array = c.setJointMotorControlArray
        self._joint_states = c.getJointStates
        self._zeros6 = [0.0] * 6
        self._forces = [f * cfg.arm_torque_scale for f in _ARM_EFFORT]
        self._kp = [_POSITION_GAIN] * 6
        self._kd = [_VELOCITY_GAIN] * 6
        self._hazards: frozenset[int] = frozenset()

        self.reset_world(np.asarray(cfg.home_q), np.array([0.45, 0.1, cfg.target_z]),
                         np.array(_PARKED), np.array([_PARKED] * len(self._obstacle_shapes)))

    # ---------------------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the physics client and delete the scratch files (idempotent)."""
        self._finalizer()

    def _make_cube_shapes(self, size: float) -> tuple[int, int]:
        c = self.client
        return (
            c.createCollisionShape(p.GEOM_BOX, halfExtents=[size / 2] * 3),
            c.createVisualShape(p.GEOM_MESH, fileName=str(assets.MARKER_CUBE_OBJ), meshScale=[size] * 3),
        )

    def cube_shapes(self, size: float) -> tuple[int, int]:
        """Collision and visual shape of a cube of edge ``size`` (rounded to 0.1 mm and kept:
        pybullet cannot remove visual shapes, so a randomised size must not make new ones
        every episode)."""
        key = round(float(size), 4)
        if key not in self._cube_shapes_by_size:
            self._cube_shapes_by_size[key] = self._make_cube_shapes(key)
        return self._cube_shapes_by_size[key]

    def reset_world(
        self,
        q: NDArray[np.float64],
        cube_pos: NDArray[np.float64],
        target_pos: NDArray[np.float64],
        obstacle_centres: NDArray[np.float64],
        physics: Any = None,
    ) -> None:
        """Start state of an episode: arm at ``q`` at rest, gripper open, cube, target disc
        and obstacles at the given positions.

        Table, cube and obstacles are re-created rather than moved: pybullet keeps contact
        manifolds (solver warm-start data) of moved bodies, and ``restoreState`` does not
        clear them either, so moving them would make an episode depend on the previous one.
        Re-creating them drops every contact cache the robot has, making episodes bitwise
        reproducible for a seed.

        ``physics`` (a :class:`~.randomization.EpisodePhysics`, or None for the config's
        values): the cube's mass, friction and size and the table's height offset for this
        episode (domain randomisation; the caller places the bodies at the shifted heights).
        """
        c = self.client
        cfg = self.cfg
        mass, friction, shapes, dz = cfg.object_mass, cfg.object_friction, self._cube_shapes, 0.0
        if physics is not None:
            mass, friction = physics.object_mass, physics.object_friction
            shapes, dz = self.cube_shapes(physics.object_size), physics.table_height_offset
        for body in (self.table, self.cube, *self.obstacles):
            if body >= 0:
                c.removeBody(body)
        self.table = c.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=self._table_shapes[0],
            baseVisualShapeIndex=self._table_shapes[1], basePosition=[0.0, 0.0, self._table_z + dz],
        )
        self.cube = c.createMultiBody(
            baseMass=mass, baseCollisionShapeIndex=shapes[0],
            baseVisualShapeIndex=shapes[1], basePosition=[float(v) for v in cube_pos],
        )
        c.changeVisualShape(self.cube, -1, textureUniqueId=self._cube_texture, rgbaColor=[1, 1, 1, 1])
        c.changeDynamics(self.cube, -1, lateralFriction=friction,
                         spinningFriction=0.002, rollingFriction=0.0)
        self.obstacles = [
            c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                              basePosition=[float(v) for v in pos])
            for (col, vis), pos in zip(self._obstacle_shapes, obstacle_centres)
        ]
        self._hazards = frozenset([self.table, *self.obstacles])
        self.place_target(target_pos, dz)
        delta = getattr(physics, "camera_delta", None)
        if delta is not None and any(delta):
            self.T_render_camera = self.T_base_camera @ camera_delta_transform(delta)
        else:
            self.T_render_camera = self.T_base_camera.copy()
        self._view = opengl_view(self.T_render_camera)
        # the calibration marker lies on the table: it rises and sinks with it (else a raised
        # table would hide it); calib_pose stays the configured, believed pose
        centre = np.asarray(cfg.calibration_marker_position) - [0.0, 0.0, _CALIB_TILE_THICKNESS / 2 - dz]
        c.resetBasePositionAndOrientation(self.calibration_tile, centre.tolist(),
                                          c.getQuaternionFromEuler([0.0, 0.0, cfg.calibration_marker_yaw]))
        for j in (*self.arm_joints, self.left_finger, self.right_finger):
            c.resetJointState(self.robot, j, 0.0, 0.0)
        self.set_arm_positions(q)
        self.set_gripper_open(True, instant=True)

    # --- robot -------------------------------------------------------------------------------
    def set_arm_positions(self, q: NDArray[np.float64]) -> None:
        """Teleport the arm to ``q`` (zero velocity) and hold it there."""
        for j, v in zip(self.arm_joints, q):
            self.client.resetJointState(self.robot, j, float(v), 0.0)
        self.command_arm(q)

    def command_arm(self, q: NDArray[np.float64] | list[float]) -> None:
        """Position targets of the six arm motors."""
        self._motor_array(
            self.robot, self.arm_joints, p.POSITION_CONTROL,
            targetPositions=q if isinstance(q, list) else q.tolist(),
            targetVelocities=self._zeros6,
            forces=self._forces,
            positionGains=self._kp,
            velocityGains=self._kd,
        )

    def joint_positions(self) -> NDArray[np.float64]:
        """Measured arm joint angles (6,)."""
        return np.array([st[0] for st in self._joint_states(self.robot, self.arm_joints)])

    def joint_velocities(self) -> NDArray[np.float64]:
        """Measured arm joint velocities (6,)."""
        return np.array([st[1] for st in self._joint_states(self.robot, self.arm_joints)])

    def set_gripper_open(self, open_: bool, instant: bool = False) -> None:
        """Drive the leader finger open or closed (the follower copies it via the gear)."""
        target = self.open_joint if open_ else 0.0
        if instant:
            for j in (self.left_finger, self.right_finger):
                self.client.resetJointState(self.robot, j, target, 0.0)
        self.client.setJointMotorControl2(
            self.robot, self.left_finger, p.POSITION_CONTROL, targetPosition=target,
            force=self.cfg.gripper_force, maxVelocity=self.cfg.gripper_speed,
        )

    def gripper_opening(self) -> float:
        """Current distance between the finger pads [m]."""
        states = self.client.getJointStates(self.robot, [self.left_finger, self.right_finger])
        return float(states[0][0] + states[1][0])

    def finger_positions(self) -> tuple[float, float]:
        """Positions [m] of ``rg2_left_finger_joint`` and ``rg2_right_finger_joint``."""
        states = self.client.getJointStates(self.robot, [self.left_finger, self.right_finger])
        return float(states[0][0]), float(states[1][0])

    def flange_pose(self) -> NDArray[np.float64]:
        """tool0 pose from pybullet's wrist_3_link frame and the URDF's fixed tool0 joint."""
        return self.link_pose(self.wrist_3_link) @ _T_WRIST3_TOOL0

    def gripper_marker_pose(self) -> NDArray[np.float64]:
        """4x4 pose in base_link of the gripper's marker frame (its face centre; the mount
        ``EnvConfig.gripper_marker_mount`` on the flange pybullet simulates)."""
        return self.flange_pose() @ rpy_transform(self.cfg.gripper_marker_mount)

    def _place_gripper_tile(self) -> None:
        T = self.flange_pose() @ self._T_tool0_gripper_tile
        self.client.resetBasePositionAndOrientation(self.gripper_tile, T[:3, 3].tolist(),
                                                    [float(v) for v in rotation_to_quaternion(T[:3, :3])])

    def link_pose(self, link: int) -> NDArray[np.float64]:
        """4x4 pose of a robot link frame in base_link (pybullet forward kinematics)."""
        st = self.client.getLinkState(self.robot, link, computeForwardKinematics=True)
        t = np.eye(4)
        t[:3, :3] = np.asarray(self.client.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        t[:3, 3] = st[4]
        return t

    # --- contacts ----------------------------------------------------------------------------
    def robot_collision(self) -> bool:
        """Contact of any arm/gripper link with the table (base link excluded) or an obstacle."""
        hazards = self._hazards
        table = self.table
        for pt in self._contacts(bodyA=self.robot):
            body = pt[2]
            if body in hazards and (body != table or pt[3] != -1):
                return True
        return False

    def obstacle_contact(self) -> bool:
        """Contact of any arm/gripper link with an obstacle box (the table does not count)."""
        boxes = self._hazards - {self.table}
        return any(pt[2] in boxes for pt in self._contacts(bodyA=self.robot))

    def finger_contacts(self) -> tuple[bool, bool]:
        """Whether the left / right finger touches the cube."""
        c = self.client
        left = bool(c.getContactPoints(bodyA=self.robot, bodyB=self.cube, linkIndexA=self.left_finger))
        right = bool(c.getContactPoints(bodyA=self.robot, bodyB=self.cube, linkIndexA=self.right_finger))
        return left, right

    def step(self) -> None:
        """One physics step."""
        self._step()

    # --- objects -----------------------------------------------------------------------------
    def cube_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Cube centre position (3,) and orientation quaternion xyzw (4,)."""
        pos, quat = self.client.getBasePositionAndOrientation(self.cube)
        return np.asarray(pos, dtype=np.float64), np.asarray(quat, dtype=np.float64)

    def place_target(self, pos: ArrayLike, table_height_offset: float = 0.0) -> None:
        """Move the visual target disc under ``pos`` (on the table top, shifted by
        ``table_height_offset``)."""
        xy = np.asarray(pos, dtype=np.float64).reshape(-1)[:2]
        xyz = [float(xy[0]), float(xy[1]), self.cfg.table_top_z + table_height_offset + 0.0005]
        self.client.resetBasePositionAndOrientation(self.target_marker, xyz, [0, 0, 0, 1])

    # --- camera ------------------------------------------------------------------------------
    def camera_intrinsics(self) -> NDArray[np.float64]:
        cfg = self.cfg
        return intrinsics(cfg.camera_width, cfg.camera_height, cfg.camera_fov_y_deg)

    def render(self, width: int | None = None, height: int | None = None) -> RGBDFrame:
        """Render colour + aligned depth from the camera's pose (TinyRenderer): the configured
        one, moved by the episode's camera pose error if any (the frame's ``T_base_camera`` is
        the pose it was rendered from)."""
        cfg = self.cfg
        w = cfg.camera_width if width is None else int(width)
        h = cfg.camera_height if height is None else int(height)
        if w <= 0 or h <= 0:
            raise ValueError(f"image size must be positive, got {w}x{h}")
        if self.gripper_tile >= 0:
            self._place_gripper_tile()
        proj = opengl_projection(w, h, cfg.camera_fov_y_deg, cfg.camera_near, cfg.camera_far)
        _, _, rgba, depth, _ = self.client.getCameraImage(
            w, h, viewMatrix=self._view, projectionMatrix=proj,
            renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK,
            shadow=0, lightDirection=[0.4, -0.3, 1.0],
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        depth_mm = depth_buffer_to_mm(np.asarray(depth).reshape(h, w), cfg.camera_near, cfg.camera_far)
        k = intrinsics(w, h, cfg.camera_fov_y_deg)
        return RGBDFrame(rgb=rgb, depth_mm=depth_mm, K=k, T_base_camera=self.T_render_camera.copy(),
                         width=w, height=h)
