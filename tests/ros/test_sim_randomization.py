"""Issue 17 #4: ``sim_node randomization:=cell`` perturbs the worlds over topics exactly as
``RandomizedEnv`` does in-process, so a perception-in-the-loop evaluation over topics meets
the same worlds as the in-process table.

The reference is the in-process wrapper (``RandomizedEnv`` on its own ``UR5GraspEnv``, driven
by joint *increments*); the node is driven as a UR-driver client drives it: absolute targets
read in the frame of what ``/joint_states`` reported.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest


def _spin_until(executor: Any, cond: Any, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        if cond():
            return True
    return False


@pytest.mark.ros
def test_sim_node_draws_the_in_process_worlds_and_reports_joints_with_the_offset(ros: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ur5_sim_bridge.conversions import JOINT_NAMES
    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv, preset
    from ur5_sim_bridge.sim_node import SimNode

    node = SimNode(parameter_overrides=[Parameter("randomization", value="cell"), Parameter("publish_camera", value=False),
                                        Parameter("publish_tf", value=False)])
    client = Node("driver_client")
    seen: list[JointState] = []
    client.create_subscription(JointState, "/joint_states", seen.append, 10)
    pub = client.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(client)
    ref = RandomizedEnv(UR5GraspEnv(), preset("cell"))
    max_step = ref.base.cfg.max_joint_step
    rng = np.random.default_rng(3)
    try:
        for seed in (1_000_000, 1_000_007):
            _, info = ref.reset(seed=seed)
            draw = info["randomization"]
            seen.clear()
            node.reset_episode(seed)
            assert _spin_until(executor, lambda: bool(seen)), "no /joint_states after the reset"
            sim, base = node.env, ref.base
            # the world: mass, friction and size in pybullet, the table height in the cube's rest pose
            for env in (sim, base):
                sc = env._scene
                dyn = sc.client.getDynamicsInfo(sc.cube, -1)
                assert dyn[0] == pytest.approx(draw["object_mass"], rel=1e-9)
                assert dyn[1] == pytest.approx(draw["object_friction"], rel=1e-9)
            np.testing.assert_array_equal(sim.object_pose()[0], base.object_pose()[0])
            # the same draw but the cube-position bias, which over topics is the perception's
            assert {**node.episode_draw, "object_position_bias": None} == {**draw, "object_position_bias": None}
            assert node.episode_draw["object_position_bias"] == [0.0, 0.0, 0.0]
            # /joint_states: the true joints plus the drawn calibration offset, by joint name
            msg = seen[-1]
            by_name = dict(zip(msg.name, msg.position))
            reported = np.array([by_name[n] for n in JOINT_NAMES])
            np.testing.assert_allclose(reported - sim.joint_positions(), draw["joint_offset"], atol=1e-12)
            assert np.max(np.abs(draw["joint_offset"])) > 1e-4  # the cell preset does offset them
            # a driver client commands absolute targets in that frame: the arm moves by the
            # commanded increment from its true joints, as the in-process increment does
            for _ in range(3):
                a = rng.uniform(-1.0, 1.0, size=6)
                seen.clear()
                pub.publish(Float64MultiArray(data=[float(v) for v in reported + a * max_step]))
                assert _spin_until(executor, lambda: bool(seen)), "no /joint_states after a command"
                ref.step(a)
                np.testing.assert_allclose(sim.joint_positions(), base.joint_positions(), atol=1e-9)
                np.testing.assert_allclose(sim.object_pose()[0], base.object_pose()[0], atol=1e-9)
                by_name = dict(zip(seen[-1].name, seen[-1].position))
                reported = np.array([by_name[n] for n in JOINT_NAMES])
    finally:
        ref.close()
        executor.shutdown()
        client.destroy_node()
        node.destroy_node()


@pytest.mark.ros
def test_sim_node_rejects_a_bad_randomization_naming_the_parameter(ros: Any, tmp_path: Any) -> None:
    from rclpy.parameter import Parameter

    from ur5_sim_bridge.sim_node import SimNode

    bad = tmp_path / "r.yaml"
    bad.write_text("randomization: {object_mass_scale: [2.0, 1.0]}\n")
    for value, field in (("bogus", "neither a preset"), (str(bad), "object_mass_scale")):
        with pytest.raises(ValueError, match=f"randomization.*{field}"):
            SimNode(parameter_overrides=[Parameter("randomization", value=value), Parameter("publish_camera", value=False)])
