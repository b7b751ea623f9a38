"""Write simulated episodes straight into a bag, in the topic layout of ``sim_node``.

For building offline datasets (and tests, benchmarks) without running a ROS graph: the
gymnasium environment is stepped in-process exactly as ``ur5_sim_bridge.sim_node`` steps
it in lock-step mode (``env.set_joint_targets(q + a * max_joint_step)``), and each state
is written with the same topics, types, frames and header stamps the node publishes
(``/klsac/task/target_pose``, ``/klsac/task/obstacles``, ``/klsac/sim/object_pose``,
``/klsac/task/status``, ``/joint_states``), followed by the
``/forward_position_controller/commands`` that moved the arm. A bag recorded from the
real ``sim_node`` and one written here give the same dataset (``dataset.from_raw_topics``).

Behaviours: ``expert`` (``ScriptedExpert``), ``noisy`` (expert + Gaussian noise of
``noise`` std on the action), ``random`` (uniform actions).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .storage import BagWriter
from .typesupport import TypeRegistry

__all__ = ["EpisodeSpec", "source_interface_roots", "write_rollout_bag"]

_PERIOD_NS_DEFAULT = 41_666_667
_T0_NS = 1_800_000_000_000_000_000  # receive-time origin of the synthetic recording


def source_interface_roots() -> list[Path]:
    """``src`` of this repository when it holds ``klsac_interfaces/msg`` (else empty)."""
    src = Path(__file__).resolve().parents[3]
    return [src] if (src / "klsac_interfaces" / "msg").is_dir() else []


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode to simulate: behaviour, action noise std, reset seed."""

    behaviour: str = "expert"
    noise: float = 0.0
    seed: int = 0


class _Msgs:
    """rosbags message constructors (serialize without rclpy or a built klsac_interfaces)."""

    def __init__(self, registry: TypeRegistry) -> None:
        self.registry = registry
        for name in ("klsac_interfaces/msg/TaskStatus",):
            registry.ensure(name)
        self.types = registry.typestore.types

    def time(self, ns: int) -> Any:
        return self.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, ns: int, frame: str) -> Any:
        return self.types["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def pose(self, p: Any, q: Any = (0.0, 0.0, 0.0, 1.0)) -> Any:
        t = self.types
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
            ),
        )

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        return bytes(self.registry.typestore.serialize_cdr(msg, msgtype))


def write_rollout_bag(
    path: str | Path,
    episodes: Sequence[EpisodeSpec],
    *,
    env_config: Any = None,
    obstacles: bool = False,
    storage: str = "mcap",
    registry: TypeRegistry | None = None,
    rng_seed: int = 0,
) -> dict[str, Any]:
    """Simulate ``episodes`` and write them as a bag; returns per-episode returns/successes.

    Raises:
        BagWriteError: ``path`` exists.
        UnknownMessageTypeError: ``klsac_interfaces`` definitions cannot be found.
    """
    from ur5_sim_bridge.envs import ScriptedExpert, UR5GraspEnv
    from ur5_sim_bridge.envs.config import EnvConfig
    from ur5_sim_bridge.envs.kinematics import JOINT_NAMES

    cfg = env_config or EnvConfig()
    registry = registry or TypeRegistry(extra_roots=source_interface_roots())
    m = _Msgs(registry)
    t = m.types
    period = int(round(cfg.control_period * 1e9)) or _PERIOD_NS_DEFAULT
    rng = np.random.default_rng(rng_seed)
    env = UR5GraspEnv(cfg, obstacles=obstacles)
    expert = ScriptedExpert(cfg, obstacles=obstacles)
    results: dict[str, Any] = {"returns": [], "successes": [], "steps": 0}
    types = {
        "/klsac/task/target_pose": "geometry_msgs/msg/PoseStamped",
        "/klsac/task/obstacles": "geometry_msgs/msg/PoseArray",
        "/klsac/sim/object_pose": "geometry_msgs/msg/PoseStamped",
        "/klsac/task/status": "klsac_interfaces/msg/TaskStatus",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/forward_position_controller/commands": "std_msgs/msg/Float64MultiArray",
    }
    try:
        with BagWriter(path, storage=storage, flush_period=1e9,
                       custom_data={"written_by": "klsac_ros.bag.rollouts"}) as writer:
            ids = {}
            for topic, msgtype in types.items():
                msgdef, type_hash = registry.definition(msgtype)
                ids[topic] = writer.add_topic(topic, msgtype, msgdef=msgdef, type_hash=type_hash)
            sim_ns = 0

            def publish(episode: int, seed: int, state: dict[str, Any]) -> int:
                """Write one state like sim_node._publish_state; returns its receive time."""
                log = _T0_NS + sim_ns
                task_state = env.task_state()
                q = env.joint_positions()
                obj, quat = env.object_pose()
                g = env.gripper_centre()
                out = [
                    ("/klsac/task/target_pose", t["geometry_msgs/msg/PoseStamped"](
                        header=m.header(sim_ns, "base_link"), pose=m.pose(task_state.target))),
                    ("/klsac/task/obstacles", t["geometry_msgs/msg/PoseArray"](
                        header=m.header(sim_ns, "base_link"),
                        poses=[m.pose(o) for o in task_state.obstacles])),
                    ("/klsac/sim/object_pose", t["geometry_msgs/msg/PoseStamped"](
                        header=m.header(sim_ns, "base_link"), pose=m.pose(obj, quat))),
                    ("/klsac/task/status", t["klsac_interfaces/msg/TaskStatus"](
                        header=m.header(sim_ns, "base_link"), episode=episode,
                        step=task_state.steps, seed=seed, grasped=task_state.grasped,
                        collision=task_state.collision, success=task_state.success,
                        terminated=state["terminated"], truncated=state["truncated"],
                        reward=state["reward"], episode_return=state["return"],
                        gripper_object_distance=float(np.linalg.norm(obj - g)),
                        object_target_distance=float(np.linalg.norm(obj - task_state.target)))),
                    ("/joint_states", t["sensor_msgs/msg/JointState"](
                        header=m.header(sim_ns, ""), name=list(JOINT_NAMES),
                        position=np.asarray(q, dtype=np.float64),
                        velocity=np.asarray(env.joint_velocities(), dtype=np.float64),
                        effort=np.zeros(6))),
                ]
                for k, (topic, msg) in enumerate(out):
                    writer.write(ids[topic], log + k * 1000, m.serialize(msg, types[topic]))
                return log + len(out) * 1000

            for number, spec in enumerate(episodes, start=1):
                sim_ns += period
                obs, info = env.reset(seed=spec.seed)
                expert.reset()
                state = {"terminated": False, "truncated": False, "reward": 0.0, "return": 0.0}
                log = publish(number, spec.seed, state)
                success = False
                while not (state["terminated"] or state["truncated"]):
                    if spec.behaviour == "random":
                        action = rng.uniform(-1.0, 1.0, size=6)
                    else:
                        action = np.asarray(expert.act(obs, info), dtype=np.float64)
                        if spec.behaviour == "noisy" and spec.noise > 0:
                            action = action + rng.normal(0.0, spec.noise, size=6)
                    action = np.clip(action, -1.0, 1.0)
                    q_cmd = env.joint_positions() + action * cfg.max_joint_step
                    writer.write(
                        ids["/forward_position_controller/commands"], log + 500_000,
                        m.serialize(t["std_msgs/msg/Float64MultiArray"](
                            layout=t["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                            data=np.asarray(q_cmd, dtype=np.float64)),
                            "std_msgs/msg/Float64MultiArray"),
                    )
                    obs, reward, terminated, truncated, info = env.set_joint_targets(q_cmd)
                    sim_ns += period
                    state = {"terminated": bool(terminated), "truncated": bool(truncated),
                             "reward": float(reward), "return": state["return"] + float(reward)}
                    success = bool(info.get("success", env.task_state().success))
                    log = publish(number, spec.seed, state)
                    results["steps"] += 1
                results["returns"].append(state["return"])
                results["successes"].append(success)
    finally:
        env.close()
    return results
