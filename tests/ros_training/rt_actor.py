"""Test-side acting loop: the grasping env in this process, weights and transitions over ROS.

Acts like one worker of training over topics -- exactly the acting code policy_node uses
(:mod:`klsac_ros.training.acting`) -- but steps ``UR5GraspEnv`` directly instead of going
through the sim bridge. Writes a JSON summary (episodes, returns, versions, counts).

    bin/klsac-run -m rt_actor --worker w0 --episodes 5 --out result.json [--lockstep]
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

from klsac_core.training import scale_action
from klsac_interfaces.msg import PolicyWeights, TrainerProgress, Transition
from klsac_ros.training.acting import LockstepGate, PolicyHolder, TransitionAssembler, reset_seed
from klsac_ros.training.conversions import progress_from_msg, transition_msg, weights_from_msg
from klsac_ros.training.qos import (
    PROGRESS_QOS,
    PROGRESS_TOPIC,
    TRANSITIONS_TOPIC,
    WEIGHTS_QOS,
    WEIGHTS_TOPIC,
    transition_qos,
)
from klsac_ros.training.threads import limit_threads
from ur5_sim_bridge.envs import UR5GraspEnv


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", default="w0")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--actor-seed", type=int, default=0)
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--until-trained", type=int, default=0, metavar="MAX",
                    help="after --episodes, keep acting (at most MAX episodes in all) until one step used a "
                         "trained version (> 0): the check no longer races the trainer's first update under load")
    ap.add_argument("--out", required=True)
    ap.add_argument("--step-delay", type=float, default=0.0, help="sleep per control step [s]")
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--wait-processed", type=float, default=60.0,
                    help="at the end, wait this long for the trainer to list every transition as processed")
    args = ap.parse_args()
    limit_threads(1, 1)

    rclpy.init(args=["--ros-args", "-r", f"__ns:=/{args.worker}"])
    node = rclpy.create_node("rt_actor")
    holder = PolicyHolder(seed=args.actor_seed)
    gate = LockstepGate(args.worker)
    got_weights = threading.Event()
    versions_seen: list[int] = []

    def on_weights(msg: PolicyWeights) -> None:
        info = weights_from_msg(msg)
        holder.offer(info)
        versions_seen.append(info.version)
        got_weights.set()

    node.create_subscription(PolicyWeights, WEIGHTS_TOPIC, on_weights, WEIGHTS_QOS)
    node.create_subscription(TrainerProgress, PROGRESS_TOPIC, lambda m: gate.update(progress_from_msg(m)), PROGRESS_QOS)
    pub = node.create_publisher(Transition, TRANSITIONS_TOPIC, transition_qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()

    t_start = time.monotonic()
    deadline = t_start + args.timeout
    while (pub.get_subscription_count() == 0 or not got_weights.is_set()) and time.monotonic() < deadline:
        time.sleep(0.02)
    if pub.get_subscription_count() == 0 or not got_weights.is_set():
        raise SystemExit("rt_actor: no trainer (subscription or weights) in time")
    print(f"rt_actor {args.worker}: trainer found after {time.monotonic() - t_start:.1f} s", flush=True)

    env = UR5GraspEnv()
    asm = TransitionAssembler(args.worker)
    episodes = []
    versions_used: list[int] = []
    waited = 0.0
    t0 = time.monotonic()
    ep = 0
    while ep < args.episodes or (ep < args.until_trained and max(versions_used, default=0) == 0):
        seed = reset_seed(ep, args.first_seed)
        obs, _ = env.reset(seed=seed if seed >= 0 else None)
        step, ret, success, done = 0, 0.0, False, False
        while not done:
            holder.swap()
            if args.lockstep:
                tw = time.monotonic()
                while not gate.ready(asm.next_seq, holder):
                    if time.monotonic() > deadline:
                        raise SystemExit(f"rt_actor: trainer did not process seq {asm.next_seq - 1}")
                    time.sleep(0.0005)
                    holder.swap()
                waited += time.monotonic() - tw
            action = holder.predict(obs, deterministic=False)
            versions_used.append(holder.version)
            asm.decide(obs, action, holder.version, ep + 1, step, seed)
            next_obs, reward, terminated, truncated, info = env.step(scale_action(action, env.action_space))
            rec = asm.outcome(next_obs, float(reward), terminated, truncated, bool(info.get("success")))
            pub.publish(transition_msg(Transition, rec, node.get_clock().now().to_msg()))
            ret += float(reward)
            success = success or rec.success
            obs, step, done = next_obs, step + 1, rec.done
            if args.step_delay:
                time.sleep(args.step_delay)
        episodes.append({"episode": ep + 1, "return": ret, "length": step, "success": success})
        print(f"rt_actor {args.worker}: episode {ep + 1} return {ret:.1f} v{holder.version}", flush=True)
        ep += 1
    acting_s = time.monotonic() - t0
    sent = asm.next_seq
    t_end = time.monotonic() + args.wait_processed
    while gate.processed() < sent and time.monotonic() < t_end:
        time.sleep(0.05)
    result = {
        "worker": args.worker,
        "sent": sent,
        "processed": gate.processed(),
        "episodes": episodes,
        "versions_used": sorted(set(versions_used)),
        "versions_seen": versions_seen,
        "swaps": holder.swaps,
        "acting_s": acting_s,
        "lockstep_wait_s": waited,
        "final_version": holder.version,
        "run_id": holder.run_id,
    }
    tmp = Path(args.out + ".tmp")
    tmp.write_text(json.dumps(result))
    tmp.replace(args.out)
    print(f"rt_actor {args.worker}: done, {sent} transitions sent", flush=True)
    executor.shutdown()
    spinner.join(timeout=5.0)  # still inside the C++ wait set at exit -> std::terminate
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
