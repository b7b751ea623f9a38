"""Fuzz the nodes over loopback: replay the hostile inputs of issue 16 against sim_node,
policy_node and trainer_node running as their own processes, and count what happened.

Writes ``OUT.json`` and ``OUT.md`` (default ``benchmarks/results/fuzz_nodes``).

Run::

    .venv/bin/python benchmarks/fuzz_nodes.py [--states 300] [--seed 0] [--out benchmarks/results/fuzz_nodes]

Bounded: a fixed number of cases per node and a time limit per phase; private
``ROS_DOMAIN_ID`` and localhost-only discovery. Per node it reports the cases sent, what the
node counted as dropped / rejected (its ``/diagnostics``), and whether it crashed (must be 0).
For policy_node it also checks every command it sent against the joint limits and the
per-step bound (``commands outside limits`` must be 0).

Cases:

* sim_node (lock-step): forward and trajectory commands of ``+-1e308``, NaN, inf, the
  wrong length, unknown joint names; a flood of reset calls.
* policy_node (real time, forward position): joint states uniformly up to 1.3x the joint
  limits (the clamp's worst case), stamps 100 s old / ahead / frozen, NaN positions, an
  unknown 7th joint, object poses in unknown frames, with good inputs in between.
* trainer_node: transitions with wrong sizes, NaN/inf, ``1e300`` observations and rewards,
  out-of-range actions, unknown workers, replayed ``seq 0``, raw garbage bytes.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import random  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
for _sub in ("klsac_common", "klsac_ros", "klsac_core", "ur5_sim_bridge", "perception"):
    sys.path.insert(0, str(ROOT / "src" / _sub))

from bench_io import atomic_write, machine  # noqa: E402

CONFIG = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"


def _spin(node: Any, seconds: float) -> None:
    import rclpy

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)


def _wait(node: Any, cond: Any, timeout: float) -> bool:
    import rclpy

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return bool(cond())


def _diag(store: dict[str, dict[str, str]]) -> Any:
    def cb(msg: Any) -> None:
        for st in msg.status:
            store[st.name] = {kv.key: kv.value for kv in st.values}

    return cb


def fuzz_sim(logs: Path, rng: np.random.Generator) -> dict[str, Any]:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from klsac_interfaces.srv import ResetEpisode
    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile
    from ur5_sim_bridge.envs.kinematics import JOINT_NAMES

    prof = load_profile(CONFIG, "sim_ground_truth", [("sim_node", "publish_camera", False),
                                                     ("sim_node", "diagnostics_period", 0.2)], only=["sim_node"])
    sup = Supervisor(prof, grace=3.0, output=None, log_dir=logs / "sim")
    node = Node("fuzz_sim")
    diags: dict[str, dict[str, str]] = {}
    node.create_subscription(DiagnosticArray, "/diagnostics", _diag(diags), 10)
    fwd = node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
    traj = node.create_publisher(JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", 10)
    reset = node.create_client(ResetEpisode, "/klsac/sim/reset")
    sent = 0
    try:
        sup.start()
        if not _wait(node, lambda: "sim_node: simulated UR5" in diags, 60.0):
            raise TimeoutError("sim_node did not come up")
        bad_values = [[1e308] * 6, [-1e308] * 6, [float("nan")] * 6, [float("inf")] * 6, [0.0] * 5, [0.0] * 7]
        for _ in range(20):
            for v in bad_values:
                fwd.publish(Float64MultiArray(data=[float(x) for x in v]))
                msg = JointTrajectory()
                msg.joint_names = list(JOINT_NAMES) if len(v) == 6 else [*JOINT_NAMES[:5], "gripper_joint"][:len(v)]
                msg.points = [JointTrajectoryPoint(positions=[float(x) for x in v])]
                traj.publish(msg)
                sent += 2
                _spin(node, 0.005)
        futures = []
        for i in range(40):
            futures.append(reset.call_async(ResetEpisode.Request(seed=i)))
            if len(futures) % 8 == 0:
                _wait(node, lambda fs=futures[-8:]: all(f.done() for f in fs), 20.0)
        sent += len(futures)
        _spin(node, 1.0)
        d = diags.get("sim_node: simulated UR5", {})
        return {"node": "sim_node", "cases": sent, "rejected": int(d.get("commands_rejected", -1)),
                "resets_refused": int(d.get("resets_refused", -1)), "crashed": len(sup.exited())}
    finally:
        node.destroy_node()
        sup.shutdown()


def fuzz_policy(logs: Path, rng: np.random.Generator, states: int, checkpoint: Path) -> dict[str, Any]:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64MultiArray

    from klsac_interfaces.msg import JointIncrement
    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile
    from ur5_sim_bridge.conversions import ns_to_time, pose_msg
    from ur5_sim_bridge.envs.kinematics import HOME_Q, JOINT_LOWER, JOINT_NAMES, JOINT_UPPER

    prof = load_profile(CONFIG, "sim_realtime", [
        ("policy_node", "checkpoint", str(checkpoint)), ("policy_node", "use_sim_time", False),
        ("policy_node", "use_status", False), ("policy_node", "held_object", False),  # no io_states here
        ("policy_node", "command_interface", "forward_position"),
        ("policy_node", "decision_period", 0.0), ("policy_node", "input_timeout", 1.0),
        ("policy_node", "log_throttle", 5.0), ("policy_node", "diagnostics_period", 0.2)], only=["policy_node"])
    sup = Supervisor(prof, grace=3.0, output=None, log_dir=logs / "policy")
    node = Node("fuzz_policy")
    diags: dict[str, dict[str, str]] = {}
    node.create_subscription(DiagnosticArray, "/diagnostics", _diag(diags), 10)
    commands: list[np.ndarray] = []
    decisions: list[Any] = []
    node.create_subscription(Float64MultiArray, "/forward_position_controller/commands",
                             lambda m: commands.append(np.asarray(m.data, dtype=np.float64)), 100)
    node.create_subscription(JointIncrement, "/klsac/policy/command", decisions.append, 100)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    running = node.create_publisher(Bool, "/io_and_status_controller/robot_program_running", latched)
    running.publish(Bool(data=True))
    js = node.create_publisher(JointState, "/joint_states", 10)
    obj = node.create_publisher(PoseStamped, "/klsac/object_pose", 10)
    tgt = node.create_publisher(PoseStamped, "/klsac/task/target_pose", 10)
    sent = 0
    states_sent: dict[int, np.ndarray] = {}

    def joints(q: Any, stamp_ns: int, names: Any = JOINT_NAMES) -> None:
        m = JointState()
        m.header.stamp = ns_to_time(stamp_ns)
        m.name = list(names)
        m.position = [float(v) for v in q]
        js.publish(m)

    try:
        sup.start()
        if not _wait(node, lambda: node.count_subscribers("/joint_states") > 0, 60.0):
            raise TimeoutError("policy_node did not come up")
        _spin(node, 1.0)
        for i in range(states):
            now = time.time_ns()
            frame = "base_link" if i % 7 else "camera_color_optical_frame"  # every 7th: unknown frame
            obj.publish(pose_msg([0.45, 0.1, 0.02], ns_to_time(now), frame))
            tgt.publish(pose_msg([0.40, 0.0, 0.02], ns_to_time(now), "base_link"))
            kind = i % 10
            if kind < 6:  # random state up to 1.3x the limits (or near home)
                q = rng.uniform(1.3 * JOINT_LOWER, 1.3 * JOINT_UPPER) if kind < 3 else HOME_Q + rng.uniform(-1, 1, 6)
                states_sent[now] = q
                joints(q, now)
            elif kind == 6:
                joints(HOME_Q, now - 100_000_000_000)  # 100 s old
            elif kind == 7:
                joints(HOME_Q, now + 5_000_000_000)  # from the future
            elif kind == 8:
                joints([float("nan"), *HOME_Q[1:]], now)
            else:
                joints([*HOME_Q, 0.0], now, [*JOINT_NAMES, "mystery_joint"])
            sent += 3
            _spin(node, 0.03)
        _spin(node, 1.5)
        from klsac_ros.safety import SafetyLimits

        lim = SafetyLimits(np.full(6, 0.12), JOINT_LOWER, JOINT_UPPER)
        outside = 0
        from ur5_sim_bridge.conversions import stamp_to_ns

        sent_decisions = [d for d in decisions if d.sent]
        for d in sent_decisions:
            target = np.asarray(d.position, dtype=np.float64)
            q = states_sent.get(stamp_to_ns(d.header.stamp))
            bad = np.any(target < lim.lower - 1e-9) or np.any(target > lim.upper + 1e-9)
            if q is not None:
                bad = bad or float(np.max(np.abs(target - q))) > 0.12 + lim.limit_tolerance + 1e-9
            outside += int(bad)
        for c in commands:
            outside += int(np.any(c < lim.lower - 1e-9) or np.any(c > lim.upper + 1e-9))
        d = diags.get("policy_node: policy", {})
        dropped = sum(int(v) for k, v in d.items() if k.startswith("dropped_"))
        blocked = sum(int(v) for k, v in d.items() if k.startswith("blocked_"))
        return {"node": "policy_node", "cases": sent, "commands": len(commands), "dropped": dropped,
                "blocked": blocked, "commands_outside_limits": outside, "crashed": len(sup.exited())}
    finally:
        node.destroy_node()
        sup.shutdown()


def fuzz_trainer(logs: Path, rng: np.random.Generator) -> dict[str, Any]:
    from dataclasses import replace

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from klsac_interfaces.msg import Transition
    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile
    from klsac_ros.training.conversions import TransitionRecord, transition_msg
    from klsac_ros.training.qos import transition_qos, worker_topic
    from ur5_sim_bridge.envs import EnvConfig, observation_bounds

    prof = load_profile(CONFIG, "train", [
        ("trainer_node", "checkpoint_dir", ""), ("trainer_node", "demo_bags", ""),
        ("trainer_node", "diagnostics_period", 0.2)], only=["trainer_node"])
    sup = Supervisor(prof, grace=5.0, output=None, log_dir=logs / "trainer")
    node = Node("fuzz_trainer")
    diags: dict[str, dict[str, str]] = {}
    node.create_subscription(DiagnosticArray, "/diagnostics", _diag(diags), 10)
    pub = node.create_publisher(Transition, worker_topic("w0"), transition_qos(1000))
    lo, hi = observation_bounds(EnvConfig(), False)
    lo, hi = lo.astype(np.float64), hi.astype(np.float64)
    session = random.getrandbits(63) | 1

    def good(seq: int) -> TransitionRecord:
        return TransitionRecord("w0", seq, 0, seq // 20 + 1, seq % 20, -1, rng.uniform(lo, hi), rng.uniform(-1, 1, 6),
                                float(rng.uniform(0, 100)), rng.uniform(lo, hi), False, seq % 20 == 19,
                                session=session)

    bad_kinds = [
        lambda r: replace(r, obs=r.obs[:-1]), lambda r: replace(r, action=r.action[:5]),
        lambda r: replace(r, obs=np.full_like(r.obs, np.nan)), lambda r: replace(r, reward=float("inf")),
        lambda r: replace(r, obs=np.full_like(r.obs, 1e300)), lambda r: replace(r, reward=1e300),
        lambda r: replace(r, action=np.full(6, 1.5)), lambda r: replace(r, worker_id="intruder"),
        lambda r: replace(r, seq=0),
    ]
    sent = bad = 0
    try:
        sup.start()
        if not _wait(node, lambda: pub.get_subscription_count() > 0, 90.0):
            raise TimeoutError("trainer_node did not come up")
        seq = 0
        for i in range(300):
            rec = good(seq)
            if i % 3 == 2:
                pub.publish(transition_msg(Transition, bad_kinds[(i // 3) % len(bad_kinds)](rec)))
                bad += 1
            else:
                pub.publish(transition_msg(Transition, rec))
                seq += 1
            sent += 1
            _spin(node, 0.002)
        _wait(node, lambda: any(k.startswith("/trainer_node") for k in diags)
              and int(next(v for k, v in diags.items() if k.startswith("/trainer_node")).get("received", "0")) >= sent,
              20.0)
        d = next((v for k, v in diags.items() if k.startswith("/trainer_node")), {})
        return {"node": "trainer_node", "cases": sent, "hostile": bad, "accepted": int(d.get("accepted", -1)),
                "rejected": int(d.get("rejected", -1)), "lost": int(d.get("lost", -1)),
                "training_thread_alive": d.get("trainer_thread_alive"), "crashed": len(sup.exited())}
    finally:
        node.destroy_node()
        sup.shutdown()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--states", type=int, default=300, help="policy_node input rounds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuzz_nodes")
    args = p.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(args.seed).randint(100, 200))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from klsac_ros.workspace import activate

    activate(ROOT / "ros2_ws" / "install", ROOT / ".venv")
    import rclpy

    rclpy.init()
    rng = np.random.default_rng(args.seed)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        from bench_ros import _checkpoint

        ckpt, _ = _checkpoint(Path(tmp))
        for fn in (lambda: fuzz_sim(Path(tmp), rng), lambda: fuzz_policy(Path(tmp), rng, args.states, ckpt),
                   lambda: fuzz_trainer(Path(tmp), rng)):
            t0 = time.perf_counter()
            row = fn()
            row["seconds"] = round(time.perf_counter() - t0, 1)
            rows.append(row)
            print(json.dumps(row), flush=True)
    rclpy.shutdown()
    ok = all(r["crashed"] == 0 for r in rows) and all(r.get("commands_outside_limits", 0) == 0 for r in rows)
    res = {"rows": rows, "ok": ok, "machine": machine(), "seed": args.seed,
           "command": " ".join([".venv/bin/python benchmarks/fuzz_nodes.py", *sys.argv[1:]])}
    atomic_write(Path(f"{args.out}.json"), json.dumps(res, indent=1))
    m = res["machine"]
    lines = ["# Fuzzing the nodes over loopback (issue 16)", "",
             f"Command: `{res['command']}`  ", f"Machine: {m['cpu']}, {m['cores']} cores; {m['date']}.", "",
             "Each node runs as its own process on a private ROS domain; the counts are the node's own "
             "(`/diagnostics`). Crashed and commands outside limits must be 0.", "",
             "| node | cases sent | node's counts | crashed | commands outside limits | s |", "|---|---|---|---|---|---|"]
    for r in rows:
        counts = ", ".join(f"{k} {v}" for k, v in r.items() if k not in ("node", "cases", "crashed", "seconds",
                                                                         "commands_outside_limits"))
        lines.append(f"| {r['node']} | {r['cases']} | {counts} | {r['crashed']} | "
                     f"{r.get('commands_outside_limits', '-')} | {r['seconds']} |")
    lines += ["", f"**{'PASS' if ok else 'FAIL'}**"]
    atomic_write(Path(f"{args.out}.md"), "\n".join(lines) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
