"""Test-side listener: the trainer's /diagnostics, weights and progress, dumped as JSON.

Rewrites ``--out`` (atomically) twice a second with the latest of each, until stopped:

    {"diagnostics": {key: value, ...}, "level": 0, "weights": {"version": 3, "bytes": ...},
     "weights_versions": [...], "progress": {...}, "diagnostics_count": 12}
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from klsac_interfaces.msg import PolicyWeights, TrainerProgress
from klsac_ros.training.conversions import progress_from_msg, weights_from_msg
from klsac_ros.training.qos import (
    DIAGNOSTICS_TOPIC,
    PROGRESS_QOS,
    PROGRESS_TOPIC,
    WEIGHTS_QOS,
    WEIGHTS_TOPIC,
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--duration", type=float, default=3600.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("rt_monitor")
    state: dict[str, Any] = {"diagnostics": {}, "level": -1, "weights": None, "weights_versions": [],
                             "progress": None, "diagnostics_count": 0}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith(": training"):
                state["diagnostics"] = {kv.key: kv.value for kv in st.values}
                state["level"] = int.from_bytes(bytes(st.level), "little") if not isinstance(st.level, int) else st.level
                state["message"] = st.message
                state["diagnostics_count"] += 1

    def on_weights(msg: PolicyWeights) -> None:
        info = weights_from_msg(msg)
        state["weights"] = {"version": info.version, "bytes": len(info.data), "run_id": info.run_id,
                            "transitions": info.transitions, "format": info.format}
        state["weights_versions"].append(info.version)

    def on_progress(msg: TrainerProgress) -> None:
        p = progress_from_msg(msg)
        state["progress"] = {"transitions": p.transitions, "version": p.version, "phase": p.phase,
                             "worker_next_seq": dict(p.worker_next_seq), "run_id": p.run_id}

    node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, 10)
    node.create_subscription(PolicyWeights, WEIGHTS_TOPIC, on_weights, WEIGHTS_QOS)
    node.create_subscription(TrainerProgress, PROGRESS_TOPIC, on_progress, PROGRESS_QOS)
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *a: stop.update(flag=True))
    out = Path(args.out)
    end = time.monotonic() + args.duration
    last = 0.0
    try:
        while not stop["flag"] and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() - last > 0.5:
                tmp = out.with_suffix(".tmp")
                tmp.write_text(json.dumps(state))
                tmp.replace(out)
                last = time.monotonic()
    except KeyboardInterrupt:
        pass
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
