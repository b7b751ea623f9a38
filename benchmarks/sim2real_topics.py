"""Sim-to-real with perception in the loop, over topics (issue 17 #4).

The all-perturbations evaluation of ``benchmarks/sim2real.py`` through the node graph of a
cell: ``sim_node randomization:=cell`` (cube mass, friction and size, table height,
actuation latency, joint calibration offset; drawn from each reset seed exactly as the
in-process ``RandomizedEnv`` draws them), ``object_localizer`` localising the cube from the
rendered RGB-D frames (ArUco + depth, on the camera's fixed extrinsic) and ``policy_node``
acting on ``/joint_states`` and the perceived pose: ``klsac_ros demo --randomize cell``
(profile ``sim``). On the same reset seeds (``EVAL_SEED + i``, disjoint from training) it
also runs, in-process:

* **same worlds, true cube**: ``RandomizedEnv`` with the same draws but no cube-position
  error (the demo's reference; the gap to the topics is what perception costs);
* **all, synthetic cube error**: ``preset("cell")`` with its cube-position noise (σ 2 mm per
  step) and bias (σ 3 mm per episode): the number of ``sim2real.py``'s table for the first
  ``--episodes`` seeds.

Also the perceived cube's error over topics (per step with a perceived pose of that stamp).
Writes ``OUT.json`` and ``OUT.md``.

Run::

    .venv/bin/python benchmarks/sim2real_topics.py [--obstacles] [--policy models/ur5_grasp_cell]
        [--episodes 50] [--out benchmarks/results/sim2real_topics_grasp]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import git_commit, machine, write_results  # noqa: E402
from learning_success import EVAL_SEED  # noqa: E402
from sim2real import evaluate, load_policy, model_env_config  # noqa: E402


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def _rate(flags: list[bool]) -> dict[str, Any]:
    return _rate_of(int(sum(flags)), len(flags))


def _rate_of(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson(k, n)
    return {"k": k, "n": n, "rate": k / n if n else math.nan, "ci95": [lo, hi]}


def summarize_topics(summary: dict[str, Any]) -> dict[str, Any]:
    """The demo's ``summary.json`` -> over-topics and same-worlds in-process rates."""
    eps = summary["episodes"]
    ref = summary["in_process"]
    errors = np.array([e for ep in eps for e in ep.get("perception_errors_mm", [])], dtype=float)
    missing = sum(int(ep.get("perception_missing", 0)) for ep in eps)
    steps = sum(int(ep["length"]) + 1 for ep in eps)
    return {
        "topics": {**_rate([bool(e["final_success"]) for e in eps]),
                   "grasp": _rate([bool(e["grasped"]) for e in eps])["rate"],
                   "contacts": _rate([bool(e["collision"]) for e in eps])["rate"],
                   "stalled": int(sum(bool(e["stalled"]) for e in eps))},
        "same_worlds_true_cube": _rate([bool(r["final_success"]) for r in ref]),
        "agreeing_episodes": int(sum(bool(e["final_success"]) == bool(r["final_success"]) for e, r in zip(eps, ref))),
        "perception_error_mm": {
            "steps": int(errors.size), "missing_steps": int(missing), "states": int(steps),
            "median": float(np.median(errors)) if errors.size else math.nan,
            "p95": float(np.percentile(errors, 95)) if errors.size else math.nan,
            "max": float(errors.max()) if errors.size else math.nan,
        },
        "latency_ms_p50": summary["summary"].get("latency_ms_p50"),
        "evaluation_seconds": summary.get("evaluation_seconds"),
        # how episodes ended, both ways: the contact flag over topics is any state's
        # TaskStatus.collision; in-process a collision ends the episode (terminated)
        "ended_early": {"topics": int(sum(bool(e["terminated"]) for e in eps)),
                        "in_process": int(sum(bool(r.get("terminated", False)) for r in ref))},
        "per_episode": [
            {"seed": int(e["seed"]), "topics_placed": bool(e["final_success"]), "topics_grasped": bool(e["grasped"]),
             "topics_terminated": bool(e["terminated"]), "topics_length": int(e["length"]),
             "topics_collision_step": int(e.get("collision_step", -1 if not e["collision"] else -2)),
             "in_process_placed": bool(r["final_success"]), "in_process_terminated": r.get("terminated"),
             "in_process_length": int(r["length"])}
            for e, r in zip(eps, ref)],
    }


def _pct(r: dict[str, Any]) -> str:
    lo, hi = r["ci95"]
    return f"{100 * r['rate']:.0f} % ({r['k']}/{r['n']}; 95 % CI {100 * lo:.0f}-{100 * hi:.0f} %)"


def render(res: dict[str, Any]) -> str:
    t, e = res["topics"], res["perception_error_mm"]
    lines = [
        f"# Sim-to-real with perception in the loop, over topics ({res['env']})", "",
        f"`{res['command']}` at commit `{res['commit'][:10]}`; policy `{res['policy']}`; {res['episodes']} "
        f"deterministic episodes, reset seeds {EVAL_SEED}-{EVAL_SEED + res['episodes'] - 1} (disjoint from "
        "training; the first of `sim2real.py`'s layouts). Over topics: `sim_node randomization:=cell` + "
        "`object_localizer` (ArUco + depth on the rendered D435i frames, fixed extrinsic) + `policy_node` "
        f"(`klsac_ros demo --randomize cell`, profile `sim`, lock-step), {res['evaluation_seconds']:.0f} s. "
        "Place success = the cube on the target at the end.", "",
        "| evaluation | place success | grasp | contacts |", "| --- | --- | --- | --- |",
        f"| over topics, perception in the loop | **{_pct(t)}** | {100 * t['grasp']:.0f} % | "
        f"{100 * t['contacts']:.0f} % |",
        f"| in-process, same worlds, true cube position | {_pct(res['same_worlds_true_cube'])} | | |",
        f"| in-process, all perturbations (synthetic cube error σ 2 mm + bias σ 3 mm) | "
        f"{_pct(res['all_synthetic'])} | {100 * res['all_synthetic']['grasp']:.0f} % | "
        f"{100 * res['all_synthetic']['contacts']:.0f} % |", "",
        f"Gap, topics minus in-process all-perturbations: **{100 * (t['rate'] - res['all_synthetic']['rate']):+.0f} "
        f"points**; topics minus same worlds with the true cube: "
        f"{100 * (t['rate'] - res['same_worlds_true_cube']['rate']):+.0f} points "
        f"({res['agreeing_episodes']}/{res['episodes']} episodes end alike).", "",
        f"Perceived cube error over topics (|perceived - true|, per state with a pose of its stamp): median "
        f"{e['median']:.1f} mm, p95 {e['p95']:.1f} mm, max {e['max']:.1f} mm over {e['steps']} states; "
        f"{e['missing_steps']} of {e['states']} states had no pose of their stamp (the gripper hides the marker; "
        f"the policy acts on the last pose). Stalled episodes: {t['stalled']}.", "",
        *_endings(res),
        "Machine: " + ", ".join(f"{k} {v}" for k, v in res["machine"].items()) + ".",
    ]
    return "\n".join(lines) + "\n"


def _endings(res: dict[str, Any]) -> list[str]:
    """How the episodes ended on both sides, and every episode with a contact flag over
    topics or ending differently (empty for a results file without per-episode records)."""
    if "per_episode" not in res:
        return []
    ended = res["ended_early"]
    rows = [p for p in res["per_episode"] if p["topics_collision_step"] != -1
            or p["topics_placed"] != p["in_process_placed"] or p["topics_terminated"] != p["in_process_terminated"]]
    out = [f"Ended before the horizon (a collision): {ended['topics']} episodes over topics, "
           f"{ended['in_process']} in-process on the same worlds. Episodes with a contact flag over topics "
           "(first flagged step) or ending differently:", "",
           "| seed | topics: placed / ended at step / first contact step | in-process (true cube): placed / ended at step |",
           "| --- | --- | --- |"]
    for p in rows:
        c = p["topics_collision_step"]
        out.append(f"| {p['seed']} | {'yes' if p['topics_placed'] else 'no'} / {p['topics_length']}"
                   f"{' (terminated)' if p['topics_terminated'] else ''} / {c if c >= 0 else '-'} | "
                   f"{'yes' if p['in_process_placed'] else 'no'} / {p['in_process_length']}"
                   f"{' (terminated)' if p['in_process_terminated'] else ''} |")
    return [*out, ""] if rows else [out[0] + " none.", ""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--obstacles", action="store_true")
    ap.add_argument("--policy", type=Path, default=None,
                    help="exported model or checkpoint (default models/ur5_grasp[_obstacles]_cell)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--out", type=Path, default=None,
                    help="default benchmarks/results/sim2real_topics_{grasp,obstacles}")
    ap.add_argument("--run-dir", type=Path, default=None, help="the demo's output folder (default runs/sim2real_topics/TASK)")
    args = ap.parse_args()
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    task = "obstacles" if args.obstacles else "grasp"
    policy = args.policy or ROOT / "models" / ("ur5_grasp_obstacles_cell" if args.obstacles else "ur5_grasp_cell")
    if not policy.exists():
        ap.error(f"--policy: {policy} does not exist")
    out = args.out or ROOT / "benchmarks" / "results" / f"sim2real_topics_{task}"
    run_dir = (args.run_dir or ROOT / "runs" / "sim2real_topics" / task).resolve()
    cmd = [str(ROOT / "bin" / "klsac-run"), "klsac_ros", "demo", "--checkpoint", str(Path(policy).resolve()),
           "--randomize", "cell", "--episodes", str(args.episodes), "--seed", str(EVAL_SEED), "--out", str(run_dir),
           "--no-plot", *(["--obstacles"] if args.obstacles else [])]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, check=False)
    if proc.returncode != 0:
        print(f"sim2real_topics: the demo failed ({proc.returncode}); logs in {run_dir / 'logs'}", file=sys.stderr)
        return 1
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    import torch

    from ur5_sim_bridge.envs.randomization import preset

    torch.set_num_threads(1)
    from ur5_sim_bridge.envs import EnvConfig

    # the world the model was trained in (its provenance's state contract), as the demo runs it
    env_cfg = model_env_config(policy, EnvConfig())
    synthetic = evaluate(load_policy(str(policy), args.obstacles), preset("cell"), args.obstacles, args.episodes,
                         env_cfg)
    k = int(round(synthetic["place_success"] * args.episodes))
    res: dict[str, Any] = {
        "env": "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0",
        "policy": str(Path(policy).resolve().relative_to(ROOT)) if Path(policy).resolve().is_relative_to(ROOT)
        else str(policy),
        "episodes": args.episodes, **summarize_topics(summary),
        "all_synthetic": {**_rate_of(k, args.episodes), "grasp": synthetic["grasp_rate"],
                          "contacts": synthetic["contacts"]},
        "randomization": summary.get("randomization"), "wall_seconds": time.monotonic() - t0,
        "commit": git_commit(),
        "machine": machine(), "command": " ".join([".venv/bin/python benchmarks/sim2real_topics.py", *sys.argv[1:]]),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    write_results(out, res, render(res))
    print(Path(f"{out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
