"""policy_node with ``gripper_source: camera`` (issue 17, ``EnvConfig.observe_camera_gripper``):
the state's gripper centre is the point ``gripper_marker_offset`` of the gripper marker's pose
on ``/klsac/gripper_pose`` (an ``object_localizer`` with the gripper marker's id); while the
marker is hidden it is the forward kinematics corrected by the last sighting; a marker
pose in an unknown frame is dropped and the correction forgotten (the kinematics until the
next good one), the node goes on; a model trained on the camera's gripper refuses any other
gripper source.

References: the rotation of an axis and an angle (Rodrigues' formula, written here) applied to
the offset, and the node's command record (the state it decided on)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_until, write_random_checkpoint
from test_policy_node import Feeder, start_policy

AXIS = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
ANGLE = 2.3
MARKER = np.array([0.42, 0.07, 0.31])
OFFSET = [0.012, -0.02, 0.085]


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k


class GripperFeeder(Feeder):
    """The Feeder plus the gripper marker's pose (``frame`` settable: a bad one is dropped)."""

    def __init__(self, ros: Any) -> None:
        from geometry_msgs.msg import PoseStamped

        super().__init__(ros)
        self.gripper = self.node.create_publisher(PoseStamped, "/klsac/gripper_pose", 10)
        self.gripper_frame = "base_link"
        self.marker_seen = True  # False: the marker is hidden, no pose this step

    def poses(self, frame: str = "base_link") -> None:
        from ur5_sim_bridge.conversions import pose_msg

        super().poses(frame)
        if not self.marker_seen:
            return
        quat = [*(math.sin(ANGLE / 2) * AXIS), math.cos(ANGLE / 2)]
        self.gripper.publish(pose_msg(MARKER, self._stamp(), self.gripper_frame, quat))


@pytest.fixture(scope="module")
def cam_policy(ros, launch_module, tmp_path_factory: pytest.TempPathFactory,  # type: ignore[no-untyped-def]
               workspace: Path) -> Any:
    ckpt = write_random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random15", seed=4)
    feeder, sup = start_policy(ros, launch_module, ckpt, [
        ("policy_node", "gripper_source", "camera"), ("policy_node", "gripper_marker_offset", OFFSET)],
        feeder_cls=GripperFeeder)
    yield feeder, sup
    feeder.node.destroy_node()


def _decisions_after(feeder: Any, n: int) -> list[Any]:
    return feeder.decisions[n:]


@pytest.mark.ros
def test_the_state_gripper_is_the_marker_pose_offset_point(cam_policy: Any) -> None:
    feeder, sup = cam_policy
    n = len(feeder.decisions)
    feeder.step()
    assert spin_until(feeder.node, lambda: any(d.sent for d in _decisions_after(feeder, n)), 3.0), logs_of(sup)
    d = next(d for d in _decisions_after(feeder, n) if d.sent)
    want = MARKER + _rodrigues(AXIS, ANGLE) @ np.asarray(OFFSET)
    np.testing.assert_allclose(np.asarray(d.observation)[6:9], want, atol=1e-6)


@pytest.mark.ros
def test_a_hidden_marker_moves_the_last_sighting_with_the_joints(cam_policy: Any) -> None:
    from ur5_sim_bridge.conversions import stamp_to_ns
    from ur5_sim_bridge.envs.kinematics import HOME_Q, gripper_centre

    feeder, sup = cam_policy
    q0 = np.array(HOME_Q, dtype=float)
    q1 = q0 + np.array([0.05, -0.03, 0.04, 0.02, -0.05, 0.1])
    n = len(feeder.decisions)
    feeder.step(q=q0)
    feeder.marker_seen = False
    try:
        feeder.step(q=q1)
        stamp = feeder.stamp_ns
        assert spin_until(feeder.node, lambda: any(
            stamp_to_ns(d.header.stamp) == stamp and d.sent for d in _decisions_after(feeder, n)), 3.0), logs_of(sup)
    finally:
        feeder.marker_seen = True
    d = next(d for d in _decisions_after(feeder, n) if stamp_to_ns(d.header.stamp) == stamp)
    sighting = MARKER + _rodrigues(AXIS, ANGLE) @ np.asarray(OFFSET)
    want = gripper_centre(q1) + (sighting - gripper_centre(q0))
    np.testing.assert_allclose(np.asarray(d.observation)[6:9], want, atol=1e-6)
    assert np.linalg.norm(want - sighting) > 0.01  # not the stale sighting itself


def _decision(feeder: Any, sup: Any, q: Any = None) -> Any:
    """The sent decision on the next state (its stamp)."""
    from ur5_sim_bridge.conversions import stamp_to_ns
    from ur5_sim_bridge.envs.kinematics import HOME_Q

    n = len(feeder.decisions)
    feeder.step(q=HOME_Q if q is None else q)
    stamp = feeder.stamp_ns

    def mine() -> list[Any]:
        return [d for d in _decisions_after(feeder, n) if stamp_to_ns(d.header.stamp) == stamp and d.sent]

    assert spin_until(feeder.node, lambda: bool(mine()), 3.0), logs_of(sup)
    return mine()[0]


@pytest.mark.ros
def test_a_marker_pose_in_an_unknown_frame_is_dropped_and_the_node_goes_on(cam_policy: Any) -> None:
    from ur5_sim_bridge.envs.kinematics import HOME_Q, gripper_centre

    feeder, sup = cam_policy
    sighting = MARKER + _rodrigues(AXIS, ANGLE) @ np.asarray(OFFSET)
    np.testing.assert_allclose(np.asarray(_decision(feeder, sup).observation)[6:9], sighting, atol=1e-6)
    feeder.gripper_frame = "no_such_frame"
    try:
        d = _decision(feeder, sup)
        assert "dropped gripper_pose message" in logs_of(sup)
        np.testing.assert_allclose(np.asarray(d.observation)[6:9], gripper_centre(np.asarray(HOME_Q)), atol=1e-6)
    finally:
        feeder.gripper_frame = "base_link"
    np.testing.assert_allclose(np.asarray(_decision(feeder, sup).observation)[6:9], sighting, atol=1e-6)


@pytest.mark.ros
def test_a_camera_gripper_model_refuses_another_gripper_source(ros: Any, tmp_path: Path, workspace: Path) -> None:
    from rclpy.parameter import Parameter

    from klsac_ros.policy_node import PolicyNode

    contract = {"action_reference": "setpoint", "observe_setpoint": True, "observe_measured_gripper": True,
                "observe_last_action": False, "observe_camera_gripper": True}
    model = write_random_checkpoint(tmp_path / "cam_model", provenance={"summary": "test", "env_config": contract})
    with pytest.raises(ValueError, match=r"parameter 'gripper_source' is 'fk'.*observe_camera_gripper"):
        PolicyNode(parameter_overrides=[Parameter("checkpoint", value=str(model))])
    node = PolicyNode(parameter_overrides=[Parameter("checkpoint", value=str(model)),
                                           Parameter("gripper_source", value="camera")])
    try:
        assert node.cfg.observe_camera_gripper and node.cfg.observe_measured_gripper
    finally:
        node.destroy_node()
