"""tf and the robot description (issue 15 #3).

* ``src/tf2_msgs`` is wire-compatible with upstream's (its type hash);
* the robot_state_publisher rule of :mod:`ur5_sim_bridge.robot_tf` against the DH model
  (:mod:`ur5_sim_bridge.envs.kinematics`) and against pybullet's own link frames, without a
  graph;
* ``sim_node``: ``/robot_description`` latched and a URDF with ur_description's frames,
  ``/tf`` with the stamp of each ``/joint_states`` matching the forward kinematics within
  1 mm (tool0, flange, base), the camera on ``/tf_static`` at ``env.camera_pose()``, the cube
  and the target frames at their topics' poses;
* ``object_localizer`` fed the simulator's frames: ``base_link -> camera_color_optical_frame``
  latched on ``/tf_static`` within the perception tolerance of the simulator's camera
  pose, the cube on ``/tf`` with the pose's stamp, its other topics unchanged;
* ``src/klsac_ros/config/klsac.rviz`` is well-formed and shows the robot, tf, image, cube and target.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ros_helpers import logs_of, spin_until

from ur5_sim_bridge.envs.kinematics import HOME_Q, JOINT_NAMES, fk_dh, fk_flange, fk_tcp
from ur5_sim_bridge.robot_tf import (
    camera_transforms,
    compose,
    fixed_transforms,
    moving_transforms,
    parse_joints,
    robot_description,
)

ROOT = Path(__file__).resolve().parents[2]

#: RIHS01 type hash of tf2_msgs/msg/TFMessage as ros2/geometry2 0.36.4 (ROS 2 Jazzy's
#: ros-jazzy-tf2-msgs) generates it; src/tf2_msgs must generate the same (its README.md)
TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"

#: frames of ur_description that sim_node's tf tree must have
UR_FRAMES = ("base_link", "base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
             "wrist_2_link", "wrist_3_link", "flange", "tool0")
#: the perception tolerance on the camera extrinsic (tests/perception/test_perception_sim_accuracy.py)
CAMERA_TOL_M = 0.005
CAMERA_TOL_DEG = 1.0


def _matrix(tf: Any) -> np.ndarray:
    from klsac_common.geometry import quaternion_to_rotation

    t, r = tf.transform.translation, tf.transform.rotation
    m = np.eye(4)
    m[:3, :3] = quaternion_to_rotation([r.x, r.y, r.z, r.w])
    m[:3, 3] = [t.x, t.y, t.z]
    return m


def _triples(msgs: list[Any]) -> list[tuple[str, str, np.ndarray]]:
    return [(tf.header.frame_id, tf.child_frame_id, _matrix(tf)) for m in msgs for tf in m.transforms]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(cos, -1.0, 1.0))))


@pytest.fixture(scope="module")
def sim_env() -> Any:
    from ur5_sim_bridge.envs import UR5GraspEnv

    env = UR5GraspEnv()
    env.reset(seed=0)
    yield env
    env.close()


# ---------------------------------------------------------------------------- no graph
@pytest.mark.ros
def test_tf2_msgs_type_hash(workspace: Path) -> None:
    desc = json.loads((workspace / "tf2_msgs" / "share" / "tf2_msgs" / "msg" / "TFMessage.json").read_text())
    assert desc["type_hashes"][0] == {"type_name": "tf2_msgs/msg/TFMessage", "hash_string": TF_MESSAGE_HASH}


def test_urdf_chain_is_the_dh_kinematics() -> None:
    joints = parse_joints(robot_description("package"))
    static = fixed_transforms(joints)
    rng = np.random.default_rng(15)
    for q in [HOME_Q, np.zeros(6), *rng.uniform(-math.pi, math.pi, (20, 6))]:
        tfs = moving_transforms(joints, dict(zip(JOINT_NAMES, q))) + static
        tool0 = compose(tfs, "tool0")
        np.testing.assert_allclose(tool0, fk_flange(q), atol=1e-9)
        np.testing.assert_allclose(np.linalg.inv(compose(tfs, "base")) @ tool0, fk_dh(q), atol=1e-9)
        np.testing.assert_allclose(compose(tfs, "tcp")[:3, 3], fk_tcp(q)[:3, 3], atol=1e-9)
        flange = compose(tfs, "flange")  # ur_description: flange x = tool0 z, same origin
        np.testing.assert_allclose(flange[:3, 3], tool0[:3, 3], atol=1e-9)
        np.testing.assert_allclose(flange[:3, 0], tool0[:3, 2], atol=1e-9)
    # only the joints with a position move; every URDF link is reached from base_link
    assert {c for _, c, _ in moving_transforms(joints, {"elbow_joint": 0.1})} == {"forearm_link"}
    tfs = moving_transforms(joints, {j.name: 0.0 for j in joints}) + static
    for link in ET.fromstring(robot_description("package")).findall("link"):
        compose(tfs, link.get("name", ""))


def test_urdf_chain_is_pybullets_link_frames(sim_env: Any) -> None:
    """The same rule on the simulator's own links (pybullet's forward kinematics)."""
    sc = sim_env.unwrapped._scene
    joints = parse_joints(robot_description("package"))
    index = {sc.client.getJointInfo(sc.robot, i)[12].decode(): i for i in range(sc.client.getNumJoints(sc.robot))}
    for _ in range(3):
        sim_env.set_joint_targets(HOME_Q + np.array([0.2, -0.15, 0.2, 0.1, -0.2, 0.3]))
        positions = dict(zip(JOINT_NAMES, sim_env.joint_positions()))
        positions.update(sim_env.finger_positions())
        tfs = moving_transforms(joints, positions) + fixed_transforms(joints)
        for link in ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
                     "wrist_3_link", "rg2_left_finger", "rg2_right_finger"):
            np.testing.assert_allclose(compose(tfs, link), sc.link_pose(index[link]), atol=1e-6, err_msg=link)
        np.testing.assert_allclose(compose(tfs, "tool0"), sc.flange_pose(), atol=1e-6)  # (pybullet merges fixed links)
    assert sum(sim_env.finger_positions().values()) == pytest.approx(sim_env.gripper_opening())


def test_camera_frames_are_realsense_ros_frames(sim_env: Any) -> None:
    T = sim_env.camera_pose()
    tfs = camera_transforms(T, "camera")
    assert [(a, b) for a, b, _ in tfs] == [("base_link", "camera_link"), ("camera_link", "camera_color_frame"),
                                          ("camera_color_frame", "camera_color_optical_frame")]
    np.testing.assert_allclose(compose(tfs, "camera_color_optical_frame"), T, atol=1e-12)
    link = compose(tfs, "camera_link")  # x forward (optical z), y left (-optical x), z up (-optical y)
    np.testing.assert_allclose(link[:3, :3], T[:3, :3] @ np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), atol=1e-12)


def test_robot_description_is_the_simulators_urdf() -> None:
    from ur5_sim_bridge.envs.assets import ROBOT_URDF

    text = robot_description("file")
    root = ET.fromstring(text)
    links = {el.get("name") for el in root.findall("link")}
    assert set(UR_FRAMES) <= links and {"tcp", "rg2_body"} <= links
    meshes = [el.get("filename", "") for el in root.iter("mesh")]
    assert meshes and all(m.startswith("file:///") and Path(m[7:]).is_file() for m in meshes)
    sim = ET.fromstring(ROBOT_URDF.read_text())
    # the same robot: every link and joint of the simulator's file, plus the flange frame
    assert links == {el.get("name") for el in sim.findall("link")} | {"flange"}
    assert {el.get("name") for el in root.findall("joint")} == (
        {el.get("name") for el in sim.findall("joint")} - {"wrist_3_link-tool0_fixed_joint"}
        | {"wrist_3-flange", "flange-tool0"})
    assert all(m.startswith("package://example-robot-data/") for m in
               (el.get("filename", "") for el in ET.fromstring(robot_description("package")).iter("mesh")))
    with pytest.raises(ValueError, match="mesh_uri"):
        robot_description("http")


def test_rviz_config_shows_the_cell() -> None:
    cfg = yaml.safe_load((ROOT / "src" / "klsac_ros" / "config" / "klsac.rviz").read_text())
    manager = cfg["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "base_link"
    displays = {d["Name"]: d for d in manager["Displays"]}
    classes = {d["Class"] for d in displays.values()}
    assert {"rviz_default_plugins/RobotModel", "rviz_default_plugins/TF", "rviz_default_plugins/Image",
            "rviz_default_plugins/Marker", "rviz_default_plugins/Pose"} <= classes
    robot = displays["RobotModel"]["Description Topic"]
    assert robot["Value"] == "/robot_description" and robot["Durability Policy"] == "Transient Local"
    assert displays["Camera image"]["Topic"]["Value"] == "/camera/camera/color/image_raw"
    assert displays["Cube marker"]["Topic"]["Value"] == "/klsac/object_marker"
    assert displays["Cube pose"]["Topic"]["Value"] == "/klsac/object_pose"
    assert displays["Target"]["Topic"]["Value"] == "/klsac/task/target_pose"
    assert all(d["Enabled"] for d in displays.values())
    launch = (ROOT / "src" / "klsac_ros" / "launch" / "rviz.launch.py").read_text()
    assert "klsac.rviz" in launch and "generate_launch_description" in launch and '"rviz2"' in launch


@pytest.mark.ros
def test_no_profile_gives_a_frame_two_parents(workspace: Path) -> None:
    """Where sim_node and object_localizer run together, the localizer owns the images'
    frame (as on a cell) and the simulator's ground-truth camera has other names."""
    from klsac_ros.nodes_config import load_profile
    from perception.params import PARAMETERS
    from ur5_sim_bridge.sim_node import SIM_PARAMETERS

    sim_default = {s.name: s.default for s in SIM_PARAMETERS}
    loc_default = {s.name: s.default for s in PARAMETERS}
    profiles = yaml.safe_load((ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml").read_text())["profiles"]
    checked = 0
    for name in profiles:
        nodes = {n.key: n for n in load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", name).nodes}
        if not {"sim_node", "object_localizer"} <= set(nodes):
            continue
        sim = {**sim_default, **nodes["sim_node"].parameters}
        loc = {**loc_default, **nodes["object_localizer"].parameters}
        children = [c for _, c, _ in camera_transforms(np.eye(4), sim["camera_frame_prefix"])]
        children += [sim["cube_frame"], sim["target_frame"], loc["camera_frame"], loc["object_frame"]]
        assert len(children) == len(set(children)), (name, children)
        assert loc["camera_frame"] == "camera_color_optical_frame", name  # the frame_id of the images
        checked += 1
    assert checked >= 3  # sim, sim_realtime, sim_io


# ---------------------------------------------------------------------------- graph
@pytest.mark.ros
def test_sim_node_publishes_description_and_tf_of_its_state(launch: Any, ros: Any, sim_env: Any) -> None:
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from tf2_msgs.msg import TFMessage
    from ur5_sim_bridge.conversions import stamp_to_ns

    sup = launch("sim_ground_truth", [("sim_node", "publish_clock", False), ("sim_node", "log_throttle", 0.0)],
                 only=["sim_node"])
    node = Node("tf_test_client")
    try:
        js: dict[int, np.ndarray] = {}
        tf: dict[int, list[Any]] = {}
        poses: dict[str, dict[int, np.ndarray]] = {"cube": {}, "target": {}}

        def on_js(msg: Any) -> None:
            js[stamp_to_ns(msg.header.stamp)] = np.array([msg.position[list(msg.name).index(n)] for n in JOINT_NAMES])

        def on_pose(key: str) -> Any:
            def cb(msg: Any) -> None:
                p = msg.pose.position
                poses[key][stamp_to_ns(msg.header.stamp)] = np.array([p.x, p.y, p.z])
            return cb

        def on_tf(msg: Any) -> None:
            stamps = {stamp_to_ns(t.header.stamp) for t in msg.transforms}
            assert len(stamps) == 1, stamps  # one state per message
            tf.setdefault(stamps.pop(), []).append(msg)

        node.create_subscription(JointState, "/joint_states", on_js, 50)
        node.create_subscription(TFMessage, "/tf", on_tf, QoSProfile(depth=100))
        node.create_subscription(PoseStamped, "/klsac/sim/object_pose", on_pose("cube"), 50)
        node.create_subscription(PoseStamped, "/klsac/task/target_pose", on_pose("target"), 50)
        forward = node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
        assert spin_until(node, lambda: bool(js) and forward.get_subscription_count() > 0, 60.0), logs_of(sup)
        # latched: subscribed after they were published
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        description: list[Any] = []
        static: list[Any] = []
        node.create_subscription(String, "/robot_description", description.append, latched)
        node.create_subscription(TFMessage, "/tf_static", static.append, latched)
        rng = np.random.default_rng(3)
        for _ in range(6):
            n = len(js)
            forward.publish(Float64MultiArray(data=[float(v) for v in HOME_Q + rng.uniform(-0.3, 0.3, 6)]))
            assert spin_until(node, lambda n=n: len(js) > n, 10.0), logs_of(sup)
        assert spin_until(node, lambda: bool(description) and bool(static) and set(js) <= set(tf), 10.0)

        root = ET.fromstring(description[-1].data)
        assert set(UR_FRAMES) <= {el.get("name") for el in root.findall("link")}
        static_tfs = _triples(static[-1:])
        assert {c for _, c, _ in static_tfs} >= {"base", "flange", "tool0", "tcp", "camera_link",
                                                 "camera_color_frame", "camera_color_optical_frame"}
        camera = compose(static_tfs, "camera_color_optical_frame")
        np.testing.assert_allclose(camera, sim_env.camera_pose(), atol=1e-9)
        assert len(js) >= 7
        for stamp, q in js.items():
            tfs = _triples(tf[stamp]) + static_tfs
            assert {c for _, c, _ in tfs} >= set(UR_FRAMES) - {"base_link"}
            tool0 = compose(tfs, "tool0")
            assert np.linalg.norm(tool0[:3, 3] - fk_flange(q)[:3, 3]) < 1e-3  # 1 mm
            assert _angle_deg(tool0, fk_flange(q)) < 0.01
            base_tool0 = np.linalg.inv(compose(tfs, "base")) @ tool0
            assert np.linalg.norm(base_tool0[:3, 3] - fk_dh(q)[:3, 3]) < 1e-3
            flange = compose(tfs, "flange")
            assert np.linalg.norm(flange[:3, 3] - tool0[:3, 3]) < 1e-9 and flange[:3, 0] @ tool0[:3, 2] > 1 - 1e-9
            if stamp in poses["cube"]:
                np.testing.assert_allclose(compose(tfs, "klsac_sim_cube")[:3, 3], poses["cube"][stamp], atol=1e-9)
            if stamp in poses["target"]:
                np.testing.assert_allclose(compose(tfs, "klsac_target")[:3, 3], poses["target"][stamp], atol=1e-9)
        assert set(js) & set(poses["cube"]) and set(js) & set(poses["target"])
        assert sup.exited() == []
    finally:
        node.destroy_node()


def _localizer_parameters(**extra: Any) -> list[Any]:
    from rclpy.parameter import Parameter

    values = yaml.safe_load((ROOT / "src" / "perception" / "config" / "perception.yaml").read_text())["/**"]["ros__parameters"]
    values.update({"calibration_frames": 3, **extra})
    return [Parameter(k, value=v) for k, v in values.items()]


@pytest.mark.ros
def test_object_localizer_publishes_the_calibrated_camera_and_the_cube(ros: Any, sim_env: Any) -> None:
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from perception.object_localizer_node import ObjectLocalizerNode
    from tf2_msgs.msg import TFMessage
    from ur5_sim_bridge.conversions import (
        camera_info_msg,
        depth_mm_image_msg,
        ns_to_time,
        rgb_image_msg,
    )

    frame = sim_env.render_rgbd()
    cube, _ = sim_env.object_pose()
    T_true = sim_env.camera_pose()
    loc = ObjectLocalizerNode(parameter_overrides=_localizer_parameters())
    client = Node("tf_localizer_client")
    ex = SingleThreadedExecutor()
    ex.add_node(loc)
    ex.add_node(client)
    got: dict[str, list[Any]] = {"tf": [], "pose": [], "camera_pose": [], "static": [], "fixed": []}
    try:
        client.create_subscription(TFMessage, "/tf", got["tf"].append, QoSProfile(depth=100))
        client.create_subscription(PoseStamped, "/klsac/object_pose", got["pose"].append, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        client.create_subscription(PoseStamped, "/object_localizer/camera_pose", got["camera_pose"].append, latched)
        loc._on_info(camera_info_msg(frame.K, frame.width, frame.height, ns_to_time(0)))
        for k in range(5):  # 3 calibrate, then the cube is located on every frame
            stamp = ns_to_time(10**9 + k * 10**8)
            loc._on_color(rgb_image_msg(frame.rgb, stamp))
            loc._on_depth(depth_mm_image_msg(frame.depth_mm, stamp))
        assert loc.T_base_camera is not None and loc.poses_published >= 2, loc.status.active()
        # latched: a subscriber that comes after the calibration still gets it
        client.create_subscription(TFMessage, "/tf_static", got["static"].append, latched)

        def spin(cond: Any, timeout: float = 10.0) -> bool:
            import time

            end = time.monotonic() + timeout
            while not cond() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
            return bool(cond())

        assert spin(lambda: got["static"] and got["camera_pose"] and got["pose"] and got["tf"])
        (cam,) = got["static"][-1].transforms
        assert (cam.header.frame_id, cam.child_frame_id) == ("base_link", "camera_color_optical_frame")
        T = _matrix(cam)
        print(f"camera extrinsic error {1000 * np.linalg.norm(T[:3, 3] - T_true[:3, 3]):.2f} mm, {_angle_deg(T, T_true):.3f} deg")
        assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < CAMERA_TOL_M, (T, T_true)
        assert _angle_deg(T, T_true) < CAMERA_TOL_DEG
        np.testing.assert_allclose(T, loc.T_base_camera, atol=1e-9)
        p = got["camera_pose"][-1].pose.position  # the existing topic, unchanged
        np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-9)
        (obj,) = got["tf"][-1].transforms
        assert (obj.header.frame_id, obj.child_frame_id) == ("base_link", "klsac_cube")
        assert obj.header.stamp == got["pose"][-1].header.stamp  # the image stamp
        assert np.linalg.norm(_matrix(obj)[:3, 3] - cube) < CAMERA_TOL_M
        pp = got["pose"][-1].pose.position
        np.testing.assert_allclose(_matrix(obj)[:3, 3], [pp.x, pp.y, pp.z], atol=1e-9)
        # a fixed extrinsic is on /tf_static from the start, under the configured frame
        fixed = ObjectLocalizerNode(parameter_overrides=_localizer_parameters(
            calibration_mode="fixed", camera_frame="klsac_camera_fixed", object_frame=""))
        ex.add_node(fixed)
        client.create_subscription(TFMessage, "/tf_static", got["fixed"].append, latched)
        assert spin(lambda: any(t.child_frame_id == "klsac_camera_fixed" for m in got["fixed"] for t in m.transforms))
        (tf_fixed,) = [t for m in got["fixed"] for t in m.transforms if t.child_frame_id == "klsac_camera_fixed"]
        assert np.linalg.norm(_matrix(tf_fixed)[:3, 3] - T_true[:3, 3]) < CAMERA_TOL_M
        assert _angle_deg(_matrix(tf_fixed), T_true) < CAMERA_TOL_DEG
        fixed.destroy_node()
    finally:
        ex.shutdown()
        client.destroy_node()
        loc.destroy_node()
