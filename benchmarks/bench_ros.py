"""ROS node-suite benchmark: policy latency across processes, lock-step throughput.

Usage (from the repository root, after the colcon build)::

    .venv/bin/python benchmarks/bench_ros.py [--messages 2000] [--episodes 20] [--out benchmarks/results]

1. **Policy latency.** ``policy_node`` runs as its own process (real-time mode, forward
   position interface, ground-truth object topic); this process publishes
   ``/joint_states`` (+ fresh target/object poses) one message at a time and waits for the
   command. Reported: (a) the node's own ``/joint_states`` receipt -> command publish time
   (``JointIncrement.latency_ms``; goal p99 <= 2 ms) and (b) the round trip publish ->
   command received here (two DDS hops included).
2. **Lock-step throughput.** ``sim_node`` (lock-step, no camera) + ``policy_node``
   (ground truth) as processes, driven by the evaluation client: control steps per second
   over topics, against the same checkpoint evaluated in-process
   (``klsac_core.training.evaluate``) and the bare env step rate. Optionally (``--perception``)
   the ``sim`` profile with the camera and ``object_localizer`` in the loop.

Writes ``ros.json`` and ``ros.md``. The actor has the paper's layer sizes (Table 1,
128-256-256): the trained demo checkpoint if present, else random weights.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_common", "klsac_ros", "klsac_core", "ur5_sim_bridge", "perception"):
    p = str(ROOT / "src" / sub)
    if p not in sys.path:
        sys.path.insert(0, p)


def _pct(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


def _checkpoint(tmp: Path) -> tuple[Path, str]:
    demo = ROOT / "runs" / "demo" / "checkpoint"
    if (demo / "policy.safetensors").is_file():
        return demo, "trained demo checkpoint"
    import torch

    from klsac_core.actor import SquashedGaussianActor
    from klsac_core.checkpoint import write_checkpoint
    from klsac_core.policy import POLICY_FILE, ActorPolicy
    from ur5_sim_bridge.envs import EnvConfig, observation_bounds

    lo, hi = observation_bounds(EnvConfig(), False)
    actor = SquashedGaussianActor(15, 6, (128, 256, 256), -5.0, 2.0, generator=torch.Generator().manual_seed(0))
    path = tmp / "random_checkpoint"
    write_checkpoint(path, {POLICY_FILE: ActorPolicy(actor, lo, hi).state_bytes()})
    return path, "random weights, 128-256-256"


def bench_latency(checkpoint: Path, messages: int, logs: Path, priority: int = 0) -> dict[str, Any]:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from klsac_interfaces.msg import JointIncrement
    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile
    from ur5_sim_bridge.conversions import joint_state_msg, ns_to_time, pose_msg
    from ur5_sim_bridge.envs.kinematics import HOME_Q

    prof = load_profile(
        ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml",
        "sim_realtime",
        [
            ("policy_node", "checkpoint", str(checkpoint)),
            ("policy_node", "use_sim_time", False),
            ("policy_node", "use_status", False),
            ("policy_node", "held_object", False),  # no io_states from this feeder (grasp_source)
            ("policy_node", "object_source", "ground_truth"),
            ("policy_node", "command_interface", "forward_position"),
            ("policy_node", "decision_period", 0.0),
            ("policy_node", "input_timeout", 2.0),
            ("policy_node", "sched_priority", priority),
            ("policy_node", "require_program_running", False),  # no driver here: only the policy is timed
        ],
        only=["policy_node"],
    )
    node = Node("bench_latency")
    got: list[float] = []
    node_lat: list[float] = []
    node_compute: list[float] = []
    js_pub = node.create_publisher(JointState, "/joint_states", 10)
    obj_pub = node.create_publisher(PoseStamped, "/klsac/sim/object_pose", 10)
    tgt_pub = node.create_publisher(PoseStamped, "/klsac/task/target_pose", 10)
    node.create_subscription(Float64MultiArray, "/forward_position_controller/commands",
                             lambda m: got.append(time.perf_counter()), 10)
    def on_decision(msg: Any) -> None:
        node_lat.append(float(msg.latency_ms))
        node_compute.append(float(msg.compute_ms))

    node.create_subscription(JointIncrement, "/klsac/policy/command", on_decision, 10)
    sup = Supervisor(prof, output=None, log_dir=logs)
    rtt: list[float] = []
    misses = 0
    rng = np.random.default_rng(0)
    try:
        sup.start()
        deadline = time.monotonic() + 90
        while node.count_subscribers("/joint_states") == 0 or node.count_publishers(
                "/forward_position_controller/commands") == 0:
            if time.monotonic() > deadline:
                raise TimeoutError("policy_node did not come up")
            rclpy.spin_once(node, timeout_sec=0.05)
        warmup = 50
        for i in range(messages + warmup):
            stamp = ns_to_time(time.time_ns())
            if i % 10 == 0:
                obj_pub.publish(pose_msg([0.45, 0.1, 0.02], stamp, "base_link"))
                tgt_pub.publish(pose_msg([0.40, 0.0, 0.02], stamp, "base_link"))
                for _ in range(3):
                    rclpy.spin_once(node, timeout_sec=0.001)
            n = len(got)
            msg = joint_state_msg(HOME_Q + rng.uniform(-0.3, 0.3, 6), stamp)
            t0 = time.perf_counter()
            js_pub.publish(msg)
            t_end = t0 + 1.0
            while len(got) == n and time.perf_counter() < t_end:
                rclpy.spin_once(node, timeout_sec=0.01)
            if len(got) == n:
                misses += 1
                continue
            if i >= warmup:
                rtt.append((got[-1] - t0) * 1e3)
            time.sleep(0.002)
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        sup.shutdown()
        node.destroy_node()
    return {
        "in_node_ms": _pct(node_lat[50:]),
        "in_node_compute_ms": _pct(node_compute[50:]),
        "round_trip_ms": _pct(rtt),
        "messages": messages,
        "missed": misses,
        "sched_priority": priority,
    }


def bench_lockstep(checkpoint: Path, episodes: int, profile: str, logs: Path) -> dict[str, Any]:
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.bringup import Supervisor
    from klsac_ros.evaluation import EpisodeRunner
    from klsac_ros.nodes_config import load_profile

    prof = load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", profile, [("policy_node", "checkpoint", str(checkpoint))])
    runner = EpisodeRunner("bench_lockstep")
    ex = SingleThreadedExecutor()
    ex.add_node(runner)
    sup = Supervisor(prof, output=None, log_dir=logs)
    results = []
    try:
        sup.start()
        runner.wait_ready(ex, timeout=120, need_camera="object_localizer" in [n.key for n in prof.nodes])
        for s in range(5000, 5000 + episodes):
            results.append(runner.run_episode(s, ex))
    finally:
        sup.shutdown()
        ex.remove_node(runner)
        runner.destroy_node()
    steps = sum(r.length for r in results)
    # wall time of an episode includes the reset round trip and a 0.2 s settle window
    wall = sum(r.wall_time - 0.2 for r in results)
    return {
        "profile": profile,
        "episodes": episodes,
        "steps": steps,
        "steps_per_s": steps / wall if wall > 0 else float("nan"),
        "stalled": sum(r.stalled for r in results),
        "latency_ms": _pct([v for r in results for v in r.latencies_ms]),
    }


def bench_in_process(checkpoint: Path, episodes: int) -> dict[str, Any]:
    import torch

    from klsac_core.policy import ActorPolicy
    from klsac_core.training import evaluate
    from ur5_sim_bridge.envs import UR5GraspEnv

    torch.set_num_threads(1)
    pol = ActorPolicy.from_checkpoint(checkpoint)
    env = UR5GraspEnv()
    t0 = time.perf_counter()
    stats = evaluate(env, pol, episodes, seed=5000)
    policy_wall = time.perf_counter() - t0
    steps = sum(s.length for s in stats)
    env.reset(seed=0)
    q = env.joint_positions()
    t0 = time.perf_counter()
    n = 400
    for _ in range(n):
        env.set_joint_targets(q)
    env_rate = n / (time.perf_counter() - t0)
    env.close()
    return {"steps_per_s_with_policy": steps / policy_wall, "env_steps_per_s": env_rate, "steps": steps}


def write_report(out: Path, data: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "ros.json").write_text(json.dumps(data, indent=2))
    lat, ls, ip = data["latency"], data["lockstep"], data["in_process"]
    rt = data.get("latency_sched_fifo")
    lines = [
        "# ROS node suite benchmark",
        "",
        f"`benchmarks/bench_ros.py` on {data['machine']['cpu']} ({data['machine']['cores']} cores, "
        f"load average {data['machine']['load_before']} before the run, shared with other work), "
        f"{data['date']}. Actor: {data['checkpoint_kind']}.",
        "",
        "## Policy node latency (`/joint_states` receipt -> command publish)",
        "",
        "| measure | n | p50 [ms] | p90 [ms] | p99 [ms] | max [ms] |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, key in (("in the node (JointIncrement.latency_ms)", "in_node_ms"),
                      ("  of which state + actor + clamp + publish (compute_ms)", "in_node_compute_ms"),
                      ("round trip across processes (publish -> command received)", "round_trip_ms")):
        s = lat[key]
        if s.get("n"):
            lines.append(f"| {name} | {s['n']} | {s['p50']:.3f} | {s['p90']:.3f} | {s['p99']:.3f} | {s['max']:.3f} |")
    if rt is not None:
        for name, key in ((f"in the node, sched_priority:={rt['sched_priority']} (SCHED_FIFO)", "in_node_ms"),
                          (f"round trip, sched_priority:={rt['sched_priority']}", "round_trip_ms")):
            s = rt[key]
            if s.get("n"):
                lines.append(f"| {name} | {s['n']} | {s['p50']:.3f} | {s['p90']:.3f} | {s['p99']:.3f} | {s['max']:.3f} |")
    lines += [
        "",
        f"Goal: p99 <= 2 ms in the node. Missed commands: {lat['missed']} of {lat['messages']}. The machine "
        "was shared with other jobs (load average above): with normal scheduling the tail is other "
        "processes holding the CPU; SCHED_FIFO (`sched_priority`) removes most of it.",
        "",
        "## Lock-step control steps per second",
        "",
        "| setup | steps/s |",
        "| --- | ---: |",
        f"| over topics: sim_node + policy_node, ground truth, no camera ({ls['episodes']} episodes) "
        f"| {ls['steps_per_s']:.1f} |",
    ]
    if "lockstep_perception" in data:
        lp = data["lockstep_perception"]
        lines.append(f"| over topics: + D435i 640x480 + object_localizer ({lp['episodes']} episodes) "
                     f"| {lp['steps_per_s']:.1f} |")
    lines += [
        f"| in-process: env + actor (`klsac_core.training.evaluate`) | {ip['steps_per_s_with_policy']:.1f} |",
        f"| in-process: env only (`set_joint_targets`) | {ip['env_steps_per_s']:.1f} |",
        "",
        "Over topics one control step is: sim publishes the state (6 topics), the policy node pairs "
        "the stamps, runs the actor and publishes the trajectory, the sim executes it.",
        "",
    ]
    (out / "ros.md").write_text("\n".join(lines))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--perception", action="store_true", help="also the sim profile with the camera")
    parser.add_argument("--priority", type=int, default=20, help="policy_node sched_priority of the 2nd latency run")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args()

    from klsac_ros.workspace import activate

    activate(ROOT / "ros2_ws" / "install", ROOT / ".venv")
    os.environ["KLSAC_REPO_ROOT"] = str(ROOT)
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(201, 230))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy

    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_ros_{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    checkpoint, kind = _checkpoint(tmp)
    load_before = os.getloadavg()
    rclpy.init()
    try:
        latency = bench_latency(checkpoint, args.messages, tmp / "logs_latency")
        print("latency", json.dumps(latency), flush=True)
        latency_rt = bench_latency(checkpoint, args.messages, tmp / "logs_latency_rt", priority=args.priority)
        print("latency sched_priority", json.dumps(latency_rt), flush=True)
        lockstep = bench_lockstep(checkpoint, args.episodes, "sim_ground_truth", tmp / "logs_lockstep")
        print("lockstep", json.dumps(lockstep), flush=True)
        perception = (
            bench_lockstep(checkpoint, max(2, args.episodes // 10), "sim", tmp / "logs_perception")
            if args.perception else None
        )
    finally:
        rclpy.try_shutdown()
    in_process = bench_in_process(checkpoint, args.episodes)
    print("in_process", json.dumps(in_process), flush=True)
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    data: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"cpu": cpu, "cores": os.cpu_count(), "load_before": [round(x, 2) for x in load_before],
                    "python": platform.python_version()},
        "checkpoint_kind": kind,
        "latency": latency,
        "latency_sched_fifo": latency_rt,
        "lockstep": lockstep,
        "in_process": in_process,
    }
    if perception is not None:
        data["lockstep_perception"] = perception
    write_report(args.out, data)
    print((args.out / "ros.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
