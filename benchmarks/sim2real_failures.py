"""Which episodes does a policy lose on a simulated cell, and to what? (issue 17)

For one policy and one condition of ``benchmarks/sim2real.py`` (default: all perturbations
together, ``preset("cell")``) it runs the same deterministic episodes (reset seeds
``EVAL_SEED + i``) and records, per episode, the outcome (placed / grasped but not placed /
never grasped, contact) next to the episode's draw and the error the policy's state carried:

* ``rel_error_mm``: the error of the observed gripper-to-cube vector,
  ``|(g_obs - b_obs) - (g_true - b_true)|``, averaged over the steps before the grasp (or over
  the episode if none): what the joint calibration offset (through the forward kinematics),
  the cube-position bias and noise and the camera error add up to where it matters;
* ``gripper_error_mm`` and ``cube_error_mm``: its two parts alone, same steps;
* the latency (substeps), the table offset, the cube size and mass;
* whether it ran out of steps (``timed_out``: truncated, no contact), and the closest the
  measured gripper centre and the set-point's came to the cube (``min_arm_cube_mm``,
  ``min_setpoint_cube_mm``): an arm held back short of its set-point shows as a gap.

The report splits the episodes by terciles of each quantity and gives the place success in
each: a perturbation that costs episodes shows a falling rate from its low to its high
tercile. Writes ``OUT.json`` and ``OUT.md``.

Run::

    .venv/bin/python benchmarks/sim2real_failures.py --policy models/ur5_grasp_cell [--obstacles]
        [--condition all] [--episodes 100] [--out benchmarks/results/sim2real_failures_grasp]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import git_commit, machine, write_results  # noqa: E402
from learning_success import EVAL_SEED  # noqa: E402
from sim2real import _env_config, conditions, env_note, load_policy, model_env_config  # noqa: E402

from ur5_sim_bridge.envs.config import state_contract  # noqa: E402
from ur5_sim_bridge.envs.kinematics import gripper_centre  # noqa: E402

#: Slices of the state vector (``task.build_observation``): gripper g, cube b.
G, B = slice(6, 9), slice(9, 12)

QUANTITIES = ("rel_error_mm", "gripper_error_mm", "cube_error_mm", "latency_substeps", "table_offset_mm",
              "cube_size_mm", "cube_mass_kg")


def run_episode(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """One deterministic episode; its outcome, draw and state errors (module docstring)."""
    obs, info = env.reset(seed=seed)
    draw = info["randomization"]
    true = info["true_obs"]
    rel, grip, cube = [], [], []
    base = env.unwrapped
    arm_mm, sp_mm = [], []
    done = grasped = False
    te = False
    while not done:
        if not grasped:
            e_g = np.asarray(obs[G], dtype=float) - np.asarray(true[G], dtype=float)
            e_b = np.asarray(obs[B], dtype=float) - np.asarray(true[B], dtype=float)
            rel.append(1e3 * float(np.linalg.norm(e_g - e_b)))
            grip.append(1e3 * float(np.linalg.norm(e_g)))
            cube.append(1e3 * float(np.linalg.norm(e_b)))
        obs, _, te, tr, info = env.step(policy.predict(obs, deterministic=True))
        true = info["true_obs"]
        grasped = grasped or bool(info["grasped"])
        b = np.asarray(base.object_pose()[0], dtype=float)
        arm_mm.append(1e3 * float(np.linalg.norm(gripper_centre(base.joint_positions()) - b)))
        sp_mm.append(1e3 * float(np.linalg.norm(gripper_centre(base.joint_setpoint()) - b)))
        done = bool(te or tr)
    placed = bool(info["success"])
    return {
        "seed": seed, "placed": placed, "grasped": grasped, "contact": bool(info["collision"]),
        "outcome": "placed" if placed else ("dropped or misplaced" if grasped else "never grasped"),
        "rel_error_mm": float(np.mean(rel)), "gripper_error_mm": float(np.mean(grip)),
        "cube_error_mm": float(np.mean(cube)), "latency_substeps": int(draw["latency_substeps"]),
        "table_offset_mm": 1e3 * float(draw["table_height_offset"]), "cube_size_mm": 1e3 * float(draw["object_size"]),
        "cube_mass_kg": float(draw["object_mass"]),
        "final_dist_object_gripper": float(info["dist_object_gripper"]),
        "final_dist_object_target": float(info["dist_object_target"]),
        "timed_out": bool(not te and not placed), "min_arm_cube_mm": float(min(arm_mm)),
        "min_setpoint_cube_mm": float(min(sp_mm)),
    }


def terciles(episodes: list[dict[str, Any]], key: str) -> list[dict[str, Any]]:
    """Place success in the low / middle / high third of the episodes sorted by ``key``
    (ties keep their seed order; a quantity with few values, the latency, is split by value)."""
    values = np.array([e[key] for e in episodes], dtype=float)
    distinct = np.unique(values)
    if distinct.size <= 4:
        groups = [[e for e in episodes if e[key] == v] for v in distinct]
        labels = [f"= {v:g}" for v in distinct]
    else:
        order = np.argsort(values, kind="stable")
        parts = np.array_split(order, 3)
        groups = [[episodes[i] for i in part] for part in parts]
        labels = [f"{values[p].min():.3g}-{values[p].max():.3g}" for p in parts]
    return [{"range": lab, "n": len(g), "placed": float(np.mean([e["placed"] for e in g])) if g else float("nan")}
            for lab, g in zip(labels, groups)]


def render(res: dict[str, Any]) -> str:
    eps = res["episodes"]
    n = len(eps)
    count = {k: sum(e["outcome"] == k for e in eps) for k in ("placed", "dropped or misplaced", "never grasped")}
    s0 = int(res.get("seed0", EVAL_SEED))
    held = sum(e["outcome"] == "never grasped" and e["min_setpoint_cube_mm"] <= 1e3 * res["grasp_radius"]
               < e["min_arm_cube_mm"] for e in eps)
    lines = [f"# Sim-to-real failures: {res['policy']} under `{res['condition']}` ({res['env']})", "",
             f"`{res['command']}` at commit `{res['commit'][:10]}`; {n} deterministic episodes, reset seeds "
             f"{s0}-{s0 + n - 1} (the layouts and perturbed worlds of `sim2real.py`).{env_note(res)}", "",
             f"Outcomes: placed {count['placed']}, grasped but not placed {count['dropped or misplaced']} "
             f"({sum(e['timed_out'] and e['grasped'] for e in eps)} of them out of time), never "
             f"grasped {count['never grasped']} ({held} with the set-point's gripper within the grasp radius of the "
             f"cube and the measured one never); episodes ended by a contact: {sum(e['contact'] for e in eps)}.", "",
             "Place success by tercile of each quantity (low / middle / high; one with at most four values, "
             "the latency, by value). "
             "`rel_error_mm`: |(g_obs - b_obs) - (g_true - b_true)| averaged over the steps before the grasp; "
             "`gripper_error_mm` / `cube_error_mm`: its parts (joint offset through the forward kinematics / "
             "cube-position bias, noise and camera error).", "",
             "| quantity | low | middle | high |", "| --- | --- | --- | --- |"]
    by_value = []
    for key in QUANTITIES:
        cells = [f"{100 * t['placed']:.0f} % ({t['range']}, n={t['n']})" for t in res["terciles"][key]]
        if len(cells) == 3:
            lines.append(f"| `{key}` | " + " | ".join(cells) + " |")
        else:
            by_value.append(f"`{key}` by value: " + ", ".join(cells) + ".")
    if by_value:
        lines += ["", *by_value]
    lost = [e for e in eps if not e["placed"]]
    if lost:
        lines += ["", "Episodes lost:", "", "| seed | outcome | contact | out of time | rel error mm | gripper error "
                  "mm | cube error mm | latency | table mm | final d(cube, gripper) m | final d(cube, target) m | "
                  "min d(arm, cube) mm | min d(set-point, cube) mm |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for e in lost:
            lines.append(f"| {e['seed']} | {e['outcome']} | {e['contact']} | {e['timed_out']} | {e['rel_error_mm']:.1f} | "
                         f"{e['gripper_error_mm']:.1f} | {e['cube_error_mm']:.1f} | {e['latency_substeps']} | "
                         f"{e['table_offset_mm']:+.1f} | {e['final_dist_object_gripper']:.3f} | "
                         f"{e['final_dist_object_target']:.3f} | {e['min_arm_cube_mm']:.0f} | "
                         f"{e['min_setpoint_cube_mm']:.0f} |")
    placed = [e for e in eps if e["placed"]]
    if placed and lost:
        lines += ["", f"Mean `rel_error_mm`: placed {np.mean([e['rel_error_mm'] for e in placed]):.1f}, lost "
                  f"{np.mean([e['rel_error_mm'] for e in lost]):.1f}."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", required=True, help="exported model, KLSAC checkpoint, SB3 .zip")
    ap.add_argument("--obstacles", action="store_true")
    ap.add_argument("--condition", default="all", help="a condition of sim2real.py (default: all)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--env-set", action="append", default=[], metavar="KEY=VALUE",
                    help="EnvConfig override, as sim2real.py's (e.g. action_reference=setpoint)")
    ap.add_argument("--seed0", type=int, default=EVAL_SEED,
                    help=f"first reset seed (default {EVAL_SEED}, the test layouts; 2000000: the validation ones)")
    args = ap.parse_args()
    if args.episodes < 3:
        ap.error("--episodes must be >= 3 (terciles)")
    conds = dict(conditions())
    if args.condition not in conds or not conds[args.condition].enabled:
        ap.error(f"--condition: one of {sorted(c for c, r in conds.items() if r.enabled)}, got {args.condition!r}")
    if not Path(args.policy).exists():
        ap.error(f"--policy: {args.policy} does not exist")
    import torch

    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    torch.set_num_threads(1)
    try:
        env_cfg = _env_config(args.env_set)
    except (TypeError, ValueError) as err:
        ap.error(f"--env-set: {err}")
    try:  # an exported model runs in the world its provenance records
        env_cfg = model_env_config(args.policy, env_cfg, given="--env-set")
    except ValueError as err:
        ap.error(str(err))
    policy = load_policy(args.policy, args.obstacles)
    env = RandomizedEnv(UR5GraspEnv(env_cfg, obstacles=args.obstacles), conds[args.condition])
    try:
        eps = [run_episode(env, policy, args.seed0 + i) for i in range(args.episodes)]
    finally:
        env.close()
    res = {
        "env": "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0", "policy": args.policy,
        "condition": args.condition, "episodes": eps, "terciles": {k: terciles(eps, k) for k in QUANTITIES},
        "place_success": float(np.mean([e["placed"] for e in eps])), "seed0": args.seed0,
        "env_set": args.env_set, "env_config": state_contract(env_cfg),
        "grasp_radius": env_cfg.grasp_radius,
        "commit": git_commit(),
        "machine": machine(), "command": " ".join([".venv/bin/python benchmarks/sim2real_failures.py", *sys.argv[1:]]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
