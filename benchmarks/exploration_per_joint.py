"""Where a trained actor's exploration noise goes: the pre-tanh std of each action component
(joint increment) on the newest replayed states of KLSAC checkpoints (docs/learning.md,
"Session 2026-12-24").

The Gaussian entropy that the temperature holds at its target is a sum of log stds, so it
does not say which joint explores; this does. Per checkpoint: the mean and median std per
joint, the share of states where a joint's std exceeds ``--wide``, the summed log std
against the target's, and the temperature.

Run::

    bin/klsac-run --exec .venv/bin/python benchmarks/exploration_per_joint.py \\
        --checkpoint runs/cmp_ckpt/grasp_klsac_s3/seed3/episode200 [--checkpoint ...] \\
        [--states 4000] [--wide 0.5] --out benchmarks/results/exploration_per_joint
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_io import machine, write_results  # noqa: E402

JOINTS = ("base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3")


def measure(checkpoint: Path, states: int, wide: float) -> dict[str, Any]:
    """The std statistics of one checkpoint on its newest ``states`` replayed states."""
    from klsac_core.agent import KLSAC

    agent = KLSAC.load(checkpoint)
    n = len(agent.buffer)
    if n == 0:
        raise ValueError(f"--checkpoint {checkpoint}: the replay buffer is empty")
    obs = torch.as_tensor(agent._norm_obs(agent.buffer.obs[max(0, n - states):n]), dtype=torch.float32)
    with torch.no_grad():
        _, log_std = agent.actor(obs)
    std = log_std.exp().numpy().astype(np.float64)
    # the target entropy -|A| of a Gaussian: sum log std = target - |A| (1 + log 2 pi) / 2
    act_dim = std.shape[1]
    target_sum = float(agent.target_entropy) - 0.5 * act_dim * (1.0 + math.log(2.0 * math.pi))
    return {"checkpoint": str(checkpoint), "states": int(std.shape[0]), "episodes": agent.episodes,
            "mean_std": std.mean(axis=0).tolist(), "median_std": np.median(std, axis=0).tolist(),
            "share_wide": (std > wide).mean(axis=0).tolist(),
            "sum_log_std": float(np.log(std).sum(axis=1).mean()), "target_sum_log_std": target_sum,
            "alpha": float(agent.alpha)}


def render(res: dict[str, Any]) -> str:
    w, m = res["wide"], res["machine"]
    lines = ["# Where the exploration noise goes: pre-tanh std per joint", "",
             f"`{res['command']}`; machine: {m['cpu']}, {m['cores']} cores, torch {m['torch']}, {m['date']}. Each row: one checkpoint, the actor's std on its "
             f"newest {res['states']} replayed states (normalised action units: an action component is at most 1).", "",
             "| checkpoint | mean std per joint (" + ", ".join(JOINTS) + ") | median std per joint | "
             f"states with std > {w} per joint | summed log std (target) | alpha |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in res["runs"]:
        lines.append(f"| `{r['checkpoint']}` | " + ", ".join(f"{x:.2f}" for x in r["mean_std"]) + " | "
                     + ", ".join(f"{x:.3f}" for x in r["median_std"]) + " | "
                     + ", ".join(f"{100 * x:.0f} %" for x in r["share_wide"])
                     + f" | {r['sum_log_std']:.2f} ({r['target_sum_log_std']:.2f}) | {r['alpha']:.4f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", action="append", required=True, type=Path, help="a KLSAC checkpoint (repeatable)")
    ap.add_argument("--states", type=int, default=4000, help="the newest replayed states to measure on")
    ap.add_argument("--wide", type=float, default=0.5, help="the std above which a joint counts as wide")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/exploration_per_joint"))
    args = ap.parse_args()
    if args.states < 1:
        ap.error("--states must be >= 1")
    if not args.wide > 0:
        ap.error("--wide must be > 0")
    for c in args.checkpoint:
        if not (c / "manifest.json").is_file():
            ap.error(f"--checkpoint: no KLSAC checkpoint at {c}")
    torch.set_num_threads(1)
    res = {"command": " ".join(["bin/klsac-run --exec .venv/bin/python benchmarks/exploration_per_joint.py",
                                *sys.argv[1:]]),
           "machine": machine(), "states": args.states, "wide": args.wide,
           "runs": [measure(c, args.states, args.wide) for c in args.checkpoint]}
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
