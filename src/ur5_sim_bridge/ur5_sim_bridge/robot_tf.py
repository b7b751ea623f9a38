"""Link transforms of the simulated cell in pure numpy (no ROS, no pybullet).

* :func:`robot_description`: the URDF the simulator loads (``envs/assets/ur5_rg2.urdf``),
  as ``sim_node`` publishes it on ``/robot_description``.
* :func:`parse_joints` + :func:`moving_transforms` / :func:`fixed_transforms`: the
  ``robot_state_publisher`` rule. Every URDF joint gives ``parent link -> child link`` =
  ``origin * motion(q)``: a rotation by ``q`` about ``axis`` (revolute, continuous), a
  translation by ``q`` along it (prismatic), nothing (fixed). Joints that move go on
  ``/tf`` with the joint states' stamp, only for the joints whose positions are known;
  fixed joints go once on ``/tf_static``.
* :func:`camera_transforms`: the frames realsense-ros publishes for a D435i
  (``<name>_link -> <name>_color_frame -> <name>_color_optical_frame``) below
  ``base_link``, from the optical frame's pose (``UR5GraspEnv.camera_pose()``).
* :func:`compose`: a frame's pose in an ancestor frame from a list of transforms (what a
  tf2 lookup does, for tests and tools without ``tf2_ros``).

Frames follow ``ur_description``: ``base_link`` (ROS base), ``base`` (the UR controller's
base), the six link frames, ``flange`` (x out of the flange) and ``tool0`` (z out of the
flange). The simulator's URDF is the ros-industrial UR5 description, whose link frames
``shoulder_link`` ... ``wrist_3_link`` are placed like the older ``ur_description`` (the
current one orients them differently); ``base_link``, ``base``, ``flange`` and ``tool0``,
what clients look up, are the same in both. The DH model (:mod:`.envs.kinematics`) is the
simulator's kinematic reference: ``tests/ros/test_tf.py`` checks this chain against it.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ur5_sim_bridge.envs.kinematics import (
    rpy_matrix,  # one home (also EnvConfig.gripper_marker_mount)
)

__all__ = [
    "T_COLOR_OPTICAL",
    "Transform",
    "UrdfJoint",
    "camera_transforms",
    "compose",
    "fixed_transforms",
    "joint_transform",
    "moving_transforms",
    "parse_joints",
    "robot_description",
    "rpy_matrix",
]

#: ``<name>_color_frame -> <name>_color_optical_frame`` of realsense-ros (rpy -pi/2, 0, -pi/2):
#: optical x right = -y, y down = -z, z forward = +x of the camera body frames.
T_COLOR_OPTICAL = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

#: One transform: ``(parent frame, child frame, 4x4 pose of the child in the parent)``.
Transform = tuple[str, str, NDArray[np.float64]]

#: The simulator's ``wrist_3_link -> tool0`` joint, which ``robot_description`` splits into
#: ur_description's ``wrist_3-flange`` and ``flange-tool0`` (tool0's pose unchanged).
_TOOL0_JOINT = re.compile(r'[ \t]*<joint name="wrist_3_link-tool0_fixed_joint" type="fixed">.*?</joint>\n', re.S)
_FLANGE_JOINTS = """\
  <!-- flange (x out of the flange) and tool0 (z out of it) as ur_description has them; the
       simulator's own file joins tool0 to wrist_3_link directly (same tool0 pose). -->
  <link name="flange"/>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/><child link="flange"/><origin xyz="0 0.0823 0" rpy="3.14159265359 0 1.57079632679"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/><child link="tool0"/><origin xyz="0 0 0" rpy="1.57079632679 0 1.57079632679"/>
  </joint>
"""
_PACKAGE_URI = "package://example-robot-data/"


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``origin`` (4x4, child at q = 0 in the parent link) and unit ``axis``."""

    name: str
    type: str
    parent: str
    child: str
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]


def robot_description(mesh_uri: str = "file", urdf_text: str | None = None) -> str:
    """The simulator's robot URDF as ``/robot_description`` carries it.

    The file ``UR5GraspEnv`` loads, with one addition: ur_description's ``flange`` frame
    between ``wrist_3_link`` and ``tool0`` (a frame without mass or geometry; pybullet's copy
    does without it, tool0 is where it was).

    Args:
        mesh_uri: ``"file"``: ``file://`` URIs of the meshes of this machine's
            ``example-robot-data`` (the wheel the simulator loads them from; what RViz on
            this machine resolves). ``"package"``: the file's own
            ``package://example-robot-data/...`` URIs, which resolve wherever the
            ``example-robot-data`` ROS package is installed (``ros-jazzy-example-robot-data``).
        urdf_text: the URDF to rewrite (default: the simulator's file).

    Raises:
        ValueError: unknown ``mesh_uri``, or a URDF without the simulator's tool0 joint.
        FileNotFoundError: ``mesh_uri="file"`` and the example-robot-data meshes are not installed.
    """
    from ur5_sim_bridge.envs.assets import ROBOT_URDF, example_robot_data_share

    if mesh_uri not in ("file", "package"):
        raise ValueError(f"mesh_uri must be 'file' or 'package', got {mesh_uri!r}")
    text = ROBOT_URDF.read_text() if urdf_text is None else urdf_text
    text, n = _TOOL0_JOINT.subn(lambda _m: _FLANGE_JOINTS, text)
    if n != 1:
        raise ValueError("URDF has no joint 'wrist_3_link-tool0_fixed_joint' (wrist_3_link -> tool0)")
    if mesh_uri == "file":
        text = text.replace(_PACKAGE_URI, (example_robot_data_share() / "example-robot-data").as_uri() + "/")
    return text


def _floats(text: str | None, default: tuple[float, float, float]) -> NDArray[np.float64]:
    if text is None:
        return np.array(default, dtype=np.float64)
    values = [float(v) for v in text.split()]
    if len(values) != 3:
        raise ValueError(f"expected 3 numbers, got {text!r}")
    return np.array(values)


def parse_joints(urdf_text: str) -> tuple[UrdfJoint, ...]:
    """The joints of a URDF (file order).

    Raises:
        ValueError: not a URDF (no ``<robot>`` root), a joint without parent/child, an
            unsupported joint type (``floating``, ``planar``) or a zero axis.
    """
    root = ET.fromstring(urdf_text)
    if root.tag != "robot":
        raise ValueError(f"not a URDF: root element <{root.tag}>")
    joints = []
    for el in root.findall("joint"):
        name, kind = el.get("name", ""), el.get("type", "")
        if kind not in ("revolute", "continuous", "prismatic", "fixed"):
            raise ValueError(f"joint {name!r}: unsupported type {kind!r}")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise ValueError(f"joint {name!r}: parent and child links required")
        origin = np.eye(4)
        o = el.find("origin")
        if o is not None:
            origin[:3, :3] = rpy_matrix(_floats(o.get("rpy"), (0.0, 0.0, 0.0)))
            origin[:3, 3] = _floats(o.get("xyz"), (0.0, 0.0, 0.0))
        a = el.find("axis")
        axis = _floats(None if a is None else a.get("xyz"), (1.0, 0.0, 0.0))
        norm = float(np.linalg.norm(axis))
        if kind != "fixed" and norm < 1e-12:
            raise ValueError(f"joint {name!r}: zero axis")
        joints.append(UrdfJoint(name, kind, str(parent.get("link")), str(child.get("link")), origin,
                                axis / norm if norm > 0 else axis))
    return tuple(joints)


def _axis_angle(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """Rodrigues: rotation by ``angle`` about the unit ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def joint_transform(joint: UrdfJoint, position: float = 0.0) -> NDArray[np.float64]:
    """``parent link -> child link`` of ``joint`` at ``position`` (rad or m)."""
    motion = np.eye(4)
    if joint.type in ("revolute", "continuous"):
        motion[:3, :3] = _axis_angle(joint.axis, float(position))
    elif joint.type == "prismatic":
        motion[:3, 3] = joint.axis * float(position)
    return joint.origin @ motion


def moving_transforms(joints: Iterable[UrdfJoint], positions: Mapping[str, float]) -> list[Transform]:
    """``/tf`` of a joint state: one transform per moving joint named in ``positions``
    (robot_state_publisher publishes nothing for a joint it has no position of)."""
    return [(j.parent, j.child, joint_transform(j, positions[j.name]))
            for j in joints if j.type != "fixed" and j.name in positions]


def fixed_transforms(joints: Iterable[UrdfJoint]) -> list[Transform]:
    """``/tf_static``: one transform per fixed joint."""
    return [(j.parent, j.child, j.origin.copy()) for j in joints if j.type == "fixed"]


def camera_transforms(T_base_optical: ArrayLike, name: str = "camera", base_frame: str = "base_link") -> list[Transform]:
    """The D435i's colour frames as realsense-ros names them (``camera_name`` = ``name``),
    placed so that ``<name>_color_optical_frame`` is at ``T_base_optical`` in ``base_frame``.

    ``<name>_link`` and ``<name>_color_frame`` coincide (the simulated camera has one
    sensor; a real D435i's colour sensor sits ~15 mm beside ``camera_link``).
    """
    t = np.asarray(T_base_optical, dtype=np.float64).reshape(4, 4)
    return [
        (base_frame, f"{name}_link", t @ np.linalg.inv(T_COLOR_OPTICAL)),
        (f"{name}_link", f"{name}_color_frame", np.eye(4)),
        (f"{name}_color_frame", f"{name}_color_optical_frame", T_COLOR_OPTICAL.copy()),
    ]


def compose(transforms: Sequence[Transform], frame: str, root: str = "base_link") -> NDArray[np.float64]:
    """Pose of ``frame`` in its ancestor ``root``, walking the parents up the tree.

    Raises:
        KeyError: ``frame`` is not connected to ``root`` (a frame with two parents is also refused).
    """
    parent_of: dict[str, tuple[str, NDArray[np.float64]]] = {}
    for parent, child, t in transforms:
        if child in parent_of and parent_of[child][0] != parent:
            raise KeyError(f"frame {child!r} has two parents ({parent_of[child][0]!r}, {parent!r})")
        parent_of[child] = (parent, np.asarray(t, dtype=np.float64))
    pose = np.eye(4)
    f = frame
    seen = {f}
    while f != root:
        if f not in parent_of:
            raise KeyError(f"no transform from {root!r} to {frame!r} (stuck at {f!r})")
        f, t = parent_of[f]
        if f in seen:
            raise KeyError(f"cycle at {f!r}")
        seen.add(f)
        pose = t @ pose
    return pose
