"""Test-side publisher of synthetic ``Transition`` messages (valid and malformed).

    bin/klsac-run -m rt_publisher --worker w0 --count 5000 [--malformed] [--first-seq 0]
        [--rate 0] --out result.json

Valid transitions have observations inside the task's bounds and actions in [-1, 1].
``--malformed`` interleaves :data:`MALFORMED` (one of each kind) with the valid ones.
Publishes as fast as possible unless ``--rate`` (messages/s) is given, then waits until
every message is acknowledged by the trainer's reliable subscription.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import rclpy

from klsac_interfaces.msg import Transition
from klsac_ros.training.conversions import TransitionRecord, transition_msg
from klsac_ros.training.qos import transition_qos, worker_topic
from ur5_sim_bridge.envs import EnvConfig, observation_bounds

#: kind -> expected reject reason of trainer_node
MALFORMED = {
    "obs_size": "obs_size",
    "action_size": "action_size",
    "next_obs_size": "next_obs_size",
    "nan_obs": "non_finite",
    "inf_reward": "non_finite",
    "nan_action": "non_finite",
    "action_range": "action_range",
    "wrong_worker": "unknown_worker",
    "duplicate": "duplicate",
    "huge_obs": "obs_range",  # issue 16 #4: finite but absurd values
    "huge_next_obs": "obs_range",
    "huge_reward": "reward_range",
    "replay_seq0": "duplicate",  # issue 16 #5: seq 0 again in the same session is a replay, not a restart
}

#: This publisher process's worker session (a real worker draws one at start).
SESSION = secrets.randbits(63) | 1


def valid(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, worker: str, seq: int, ep_len: int = 20
          ) -> TransitionRecord:
    step = seq % ep_len
    return TransitionRecord(
        worker_id=worker, seq=seq, policy_version=0, episode=seq // ep_len + 1, step=step, episode_seed=-1,
        obs=rng.uniform(lo, hi), action=rng.uniform(-1, 1, 6), reward=float(rng.normal(100.0, 10.0)),
        next_obs=rng.uniform(lo, hi), terminated=False, truncated=step == ep_len - 1, success=False,
        session=SESSION,
    )


def malformed(kind: str, base: TransitionRecord) -> TransitionRecord:
    r = base
    if kind == "obs_size":
        return replace(r, **{"obs": r.obs[:-1]})
    if kind == "action_size":
        return replace(r, **{"action": r.action[:5]})
    if kind == "next_obs_size":
        return replace(r, **{"next_obs": np.append(r.next_obs, 0.0)})
    if kind == "nan_obs":
        obs = r.obs.copy()
        obs[3] = math.nan
        return replace(r, **{"obs": obs})
    if kind == "inf_reward":
        return replace(r, **{"reward": math.inf})
    if kind == "nan_action":
        a = r.action.copy()
        a[0] = math.nan
        return replace(r, **{"action": a})
    if kind == "action_range":
        a = r.action.copy()
        a[2] = 1.5
        return replace(r, **{"action": a})
    if kind == "wrong_worker":
        return replace(r, **{"worker_id": "w_unknown"})
    if kind == "duplicate":
        return replace(r, **{"seq": max(1, r.seq - 3)})
    if kind == "huge_obs":
        obs = r.obs.copy()
        obs[2] = 1e300
        return replace(r, **{"obs": obs})
    if kind == "huge_next_obs":
        nxt = r.next_obs.copy()
        nxt[9] = -1e300
        return replace(r, **{"next_obs": nxt})
    if kind == "huge_reward":
        return replace(r, **{"reward": 1e300})
    if kind == "replay_seq0":
        return replace(r, **{"seq": 0})
    raise ValueError(kind)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", default="w0")
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--first-seq", type=int, default=0)
    ap.add_argument("--malformed", action="store_true")
    ap.add_argument("--rate", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--wait-sub", type=float, default=60.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node(f"rt_publisher_{args.worker}")
    pub = node.create_publisher(Transition, worker_topic(args.worker), transition_qos())
    t_wait = time.monotonic() + args.wait_sub
    while pub.get_subscription_count() == 0 and time.monotonic() < t_wait:
        rclpy.spin_once(node, timeout_sec=0.05)
    if pub.get_subscription_count() == 0:
        raise SystemExit("rt_publisher: no subscriber")
    time.sleep(1.0)  # let the subscriber's side of the match settle too
    lo, hi = observation_bounds(EnvConfig(), False)
    lo, hi = lo.astype(np.float64), hi.astype(np.float64)
    rng = np.random.default_rng(args.seed)
    kinds = list(MALFORMED) if args.malformed else []
    bad_at = {int(args.count * (i + 1) / (len(kinds) + 1)): k for i, k in enumerate(kinds)}
    records = [valid(rng, lo, hi, args.worker, args.first_seq + i) for i in range(args.count)]
    msgs = [transition_msg(Transition, r) for r in records]
    bad_msgs = {i: transition_msg(Transition, malformed(k, records[i])) for i, k in bad_at.items()}
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    t0 = time.perf_counter()
    for i, m in enumerate(msgs):
        if i in bad_msgs:
            pub.publish(bad_msgs[i])
        pub.publish(m)
        if period:
            time.sleep(max(0.0, t0 + (i + 1) * period - time.perf_counter()))
    dt = time.perf_counter() - t0
    acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=120))
    result = {"sent_valid": args.count, "sent_malformed": len(bad_msgs),
              "malformed_kinds": {k: MALFORMED[k] for k in bad_at.values()},
              "publish_s": dt, "publish_rate": args.count / dt if dt > 0 else math.inf, "acked": bool(acked)}
    Path(args.out).write_text(json.dumps(result))
    print(f"rt_publisher: {args.count} valid + {len(bad_msgs)} malformed in {dt:.3f} s, acked={acked}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
