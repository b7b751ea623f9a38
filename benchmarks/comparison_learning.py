"""The paper's comparison (Tables 3-4, Figs. 2-5) with the learning configuration: KLSAC
(``config/klsac.yaml``) against SB3 SAC, TD3 and DDPG with the same training aids
(``benchmarks/sb3_aids.py``), 5 seeds, both tasks, the same budget.

A grid of cells (task, algorithm, seed), each one ``benchmarks/learning_success.py`` run
written to ``OUT/<task>_<algo>_s<seed>.json``. ``run`` trains the cells that have no file
yet, in order (resumable: a finished cell is never re-run; an interrupted one restarts, or, for
KLSAC with ``--save-dir``, continues from its last checkpoint as if never stopped), so
the grid can be split across sessions and partial results committed as cells complete;
``report`` writes ``OUT/results.{json,md}`` and the figures from whatever cells exist
(missing cells are marked) and adds the paper-settings rows of the earlier comparison
(``benchmarks/results/comparison/results.json``: KLSAC and SAC with Table 2's settings,
no demonstrations).

Budget: the demonstrations count (``agent.demo_episodes`` = 400), so 1,600 training
episodes make the 2,000 of the paper. Metrics:

* the paper's: final gripper-cube distance and episode reward, mean of the 20 training
  episodes up to the end of the budget (total episodes 1,981-2,000), mean ± std over seeds;
* deterministic place success on the 100 held-out layouts (``learning_success``) at every
  checkpoint, with a 95 % confidence interval over seeds (Student t);
* episodes to threshold: the first checkpoint (in total episodes, demonstrations included)
  whose place success is >= 95 % (task without obstacles) / 90 % (with obstacles);
* wall-clock and core-hours per run (one core per run).

Run::

    .venv/bin/python benchmarks/comparison_learning.py run [--algos klsac,sac,td3,ddpg] [--tasks grasp,obstacles]
        [--seeds 0,1,2,3,4] [--episodes 1600] [--eval-every 200] [--max-cells N]
    .venv/bin/python benchmarks/comparison_learning.py report
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

OUT = ROOT / "benchmarks" / "results" / "comparison_learning"
PAPER = ROOT / "benchmarks" / "results" / "comparison" / "results.json"
TASKS = {"grasp": ("klsac/UR5Grasp-v0", False, 0.95, "Table 3"),
         "obstacles": ("klsac/UR5GraspObstacles-v0", True, 0.90, "Table 4")}
ALGOS = {"klsac": "KLSAC", "sac": "SAC", "td3": "TD3", "ddpg": "DDPG"}
#: Training episodes of the paper's Tables 3-4 averaged at each reported point.
WINDOW = 20


def cell_path(out: Path, task: str, algo: str, seed: int) -> Path:
    return out / f"{task}_{algo}_s{seed}.json"


def cell_command(args: argparse.Namespace, task: str, algo: str, seed: int, dest: Path) -> list[str]:
    """The ``learning_success.py`` command of one cell; with ``args.save_dir`` the run keeps
    its checkpoint at every evaluation in ``<save_dir>/<task>_<algo>_s<seed>/seed<seed>/...``
    (``benchmarks/export_models.py`` ships a policy from one)."""
    _, obstacles, _, _ = TASKS[task]
    cmd = [sys.executable, str(ROOT / "benchmarks" / "learning_success.py"), "--algo", algo,
           "--seeds", str(seed), "--episodes", str(args.episodes), "--eval-every", str(args.eval_every),
           "--eval-episodes", str(args.eval_episodes), "--workers", "1", "--json-only",
           "--set", "critic.workers=1", "--out", str(dest.with_suffix(""))]
    if obstacles:
        cmd.append("--obstacles")
    if getattr(args, "save_dir", None):
        cmd += ["--save-dir", str(Path(args.save_dir) / dest.stem)]
    return cmd


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = [(t, a, s) for s in args.seeds for t in args.tasks for a in args.algos]
    todo = [c for c in cells if not cell_path(out, *c).exists()]
    print(f"{len(cells) - len(todo)} of {len(cells)} cells done; {len(todo)} to run", flush=True)
    for n, (task, algo, seed) in enumerate(todo[: args.max_cells] if args.max_cells else todo):
        dest = cell_path(out, task, algo, seed)
        cmd = cell_command(args, task, algo, seed, dest)
        t0 = time.perf_counter()
        print(f"[{n + 1}/{len(todo)}] {task} {algo} seed {seed}: {' '.join(cmd[1:])}", flush=True)
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        proc = subprocess.run(cmd, env=env, check=False)
        if proc.returncode != 0:
            print(f"cell {task} {algo} {seed} failed (exit {proc.returncode})", flush=True)
            return proc.returncode
        print(f"cell {task} {algo} {seed} done in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


# ---------------------------------------------------------------------------------- report
def _t95(n: int) -> float:
    """Two-sided 95 % Student t quantile with n - 1 degrees of freedom (n <= 10 tabulated)."""
    table = {2: 12.706, 3: 4.303, 4: 3.182, 5: 2.776, 6: 2.571, 7: 2.447, 8: 2.365, 9: 2.306, 10: 2.262}
    return table.get(n, 1.96)


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval over seeds (NaN for one seed)."""
    v = np.asarray([x for x in values if not math.isnan(x)], dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    return float(v.mean()), _t95(v.size) * float(v.std(ddof=1)) / math.sqrt(v.size)


def load_cells(out: Path) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """``(task, algo) -> [cell result, ...]`` of the files present, by seed."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for task in TASKS:
        for algo in ALGOS:
            for path in sorted(out.glob(f"{task}_{algo}_s*.json")):
                cells.setdefault((task, algo), []).append(json.loads(path.read_text(encoding="utf-8")))
    return cells


def training_curve(cell: dict[str, Any]) -> np.ndarray:
    """``(episodes, 3)``: return, final gripper-cube distance, placed, of every training episode."""
    rows = sorted(cell["rows"], key=lambda r: r["episode"])
    entries = [e for r in rows for e in r.get("train_curve", [])]
    return np.asarray(entries, dtype=np.float64).reshape(-1, 3)


def seed_summary(cell: dict[str, Any], threshold: float) -> dict[str, Any]:
    rows = sorted(cell["rows"], key=lambda r: r["episode"])
    curve = training_curve(cell)
    last = rows[-1]
    hit = next((r["total_episodes"] for r in rows if r["place_success"] >= threshold), None)
    tail = curve[-WINDOW:] if len(curve) else np.full((1, 3), np.nan)
    return {
        "seed": rows[0]["seed"],
        "total_episodes": last["total_episodes"],
        "final_distance": float(tail[:, 1].mean()),
        "final_reward": float(tail[:, 0].mean()),
        "final_train_success": float(tail[:, 2].mean()),
        "place_success": {int(r["total_episodes"]): float(r["place_success"]) for r in rows},
        "contacts": {int(r["total_episodes"]): float(r.get("contacts", math.nan)) for r in rows},
        "obstacle_contacts": {int(r["total_episodes"]): float(r.get("obstacle_contacts", math.nan)) for r in rows},
        "episodes_to_threshold": hit,
        "wall_s": float(last["train_wall_s"]),
        "env_steps": int(last["env_steps"]),
    }


def paper_rows(path: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """The paper-settings runs (Table 2's hyper-parameters, no demonstrations) of the earlier
    comparison at its episode 2,000: ``task -> algo -> {metric: {mean, std, n}}``."""
    if not path.exists():
        return {}
    res = json.loads(path.read_text(encoding="utf-8"))
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, task in res.get("tasks", {}).items():
        key = next((k for k, v in TASKS.items() if v[0] == task.get("env_id")), name)
        for algo in ("klsac", "sac"):
            data = task.get("algorithms", {}).get(algo, {})
            row = data.get("table", {}).get("2000") if data.get("status") == "ok" else None
            if row:
                transfer = data.get("transfer") or {}
                gt = (transfer.get("gt_success") or {}).get("per_seed")
                wall = data.get("totals", {}).get("wall_time") or {}
                out.setdefault(key, {})[algo] = {
                    "distance": row["distance"], "reward": row["reward"], "success": row.get("success"),
                    "wall_s": wall,
                    # the deterministic evaluation after training (klsac_bench's transfer check,
                    # ground-truth object, ``transfer.episodes`` layouts per seed)
                    "eval_success": mean_ci(gt) if gt else None, "eval_episodes": transfer.get("episodes"),
                    "core_hours": float(sum(wall.get("per_seed") or []) / 3600.0) if wall.get("per_seed") else None,
                }
    return out



def _fmt(m: float, h: float, digits: int = 2, pct: bool = False) -> str:
    if math.isnan(m):
        return "n/a"
    k = 100.0 if pct else 1.0
    body = f"{m * k:.{digits}f}"
    return body if math.isnan(h) else f"{body} ± {h * k:.{digits}f}"


def _pct(mh: tuple[float, float]) -> str:
    return _fmt(mh[0], mh[1], 1, True)


def summarise(cells: dict[tuple[str, str], list[dict[str, Any]]], seeds: int) -> dict[str, Any]:
    tasks: dict[str, Any] = {}
    for task, (env_id, _, threshold, table) in TASKS.items():
        algos: dict[str, Any] = {}
        for algo in ALGOS:
            runs = cells.get((task, algo), [])
            per = [seed_summary(c, threshold) for c in runs]
            entry: dict[str, Any] = {"label": ALGOS[algo], "seeds": [x["seed"] for x in per], "per_seed": per,
                                     "complete": len(per) >= seeds}
            if per:
                totals = sorted(set.intersection(*(set(x["place_success"]) for x in per)))
                entry["place_success"] = {t: mean_ci([x["place_success"][t] for x in per]) for t in totals}
                entry["contacts"] = {t: mean_ci([x["contacts"][t] for x in per]) for t in totals}
                entry["obstacle_contacts"] = {t: mean_ci([x["obstacle_contacts"][t] for x in per]) for t in totals}
                for key in ("final_distance", "final_reward", "final_train_success", "wall_s"):
                    v = np.asarray([x[key] for x in per])
                    entry[key] = {"mean": float(v.mean()), "std": float(v.std(ddof=0)), "n": int(v.size)}
                entry["final_place_success"] = mean_ci([x["place_success"][max(x["place_success"])] for x in per])
                hits = [x["episodes_to_threshold"] for x in per]
                entry["episodes_to_threshold"] = hits
                entry["core_hours"] = float(sum(x["wall_s"] for x in per) / 3600.0)
            algos[algo] = entry
        tasks[task] = {"env_id": env_id, "threshold": threshold, "paper_table": table, "algorithms": algos}
    return tasks


def _curves(runs: list[dict[str, Any]], col: int, bin_: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over seeds of ``bin_``-episode means of one training-curve column,
    against total episodes (demonstrations included)."""
    per = []
    for c in runs:
        curve = training_curve(c)
        n = len(curve) // bin_
        per.append(curve[: n * bin_, col].reshape(n, bin_).mean(axis=1))
    n = min(len(x) for x in per)
    arr = np.stack([x[:n] for x in per])
    demo = int(runs[0]["rows"][0]["demo_episodes"])
    x = demo + bin_ * (np.arange(n) + 1)
    return x, arr.mean(axis=0), arr.std(axis=0)


def plot(cells: dict[tuple[str, str], list[dict[str, Any]]], tasks: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for task in TASKS:
        for col, name, ylabel in ((1, "distance", "final gripper-cube distance [m]"), (0, "reward", "episode reward"),
                                  (-1, "success", "deterministic place success (100 held-out layouts)")):
            fig, ax = plt.subplots(figsize=(7, 4))
            drawn = False
            for algo, label in ALGOS.items():
                runs = cells.get((task, algo), [])
                if not runs:
                    continue
                drawn = True
                if col >= 0:
                    x, m, sd = _curves(runs, col, WINDOW)
                else:
                    ps = tasks[task]["algorithms"][algo]["place_success"]
                    x = np.asarray(sorted(ps), dtype=float)
                    m = np.asarray([ps[t][0] for t in sorted(ps)])
                    sd = np.asarray([0.0 if math.isnan(ps[t][1]) else ps[t][1] for t in sorted(ps)])
                ax.plot(x, m, label=f"{label} ({len(runs)} seeds)")
                ax.fill_between(x, m - sd, m + sd, alpha=0.2)
            if not drawn:
                plt.close(fig)
                continue
            ax.set_xlabel("episodes (400 demonstrations included)")
            ax.set_ylabel(ylabel)
            band = "95 % CI over seeds" if col < 0 else f"mean ± std over seeds, {WINDOW}-episode bins"
            ax.set_title(f"{TASKS[task][0]}: {band}")
            ax.grid(alpha=0.3)
            ax.legend()
            fig.tight_layout()
            path = out / f"{name}_{task}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            files.append(path.name)
    return files


def ranking(task: dict[str, Any]) -> list[tuple[str, float, float, int]]:
    """``(label, mean, 95 % CI half-width, seeds)`` of the final deterministic place
    success, best first, over the algorithms with at least one seed."""
    rows = [(a["label"], *a["final_place_success"], len(a["seeds"])) for a in task["algorithms"].values()
            if a["seeds"]]
    return sorted(rows, key=lambda r: -r[1])


def ranking_sentence(task: dict[str, Any]) -> str:
    """The paper's claim (KLSAC ahead of SAC, TD3, DDPG) against the measured order; a gap
    counts only when the two 95 % intervals do not overlap (one seed: no interval, no claim)."""
    rows = ranking(task)
    if len(rows) < 2:
        return "Ranking: fewer than two algorithms measured."
    parts = []
    for (a, ma, ha, _), (b, mb, hb, _) in zip(rows, rows[1:]):
        separated = not (math.isnan(ha) or math.isnan(hb)) and ma - ha > mb + hb
        parts.append(f"{a} {'>' if separated else '~'} {b}")
    seeds = min(r[3] for r in rows)
    first = rows[0][0]
    head = ("KLSAC first, as the paper claims" if first == "KLSAC" else f"{first} first, not KLSAC as the paper claims")
    sure = "" if seeds >= 2 else " (fewer than 2 seeds for some: no difference is established)"
    return (f"Ranking by final place success ('>' = 95 % intervals apart, '~' = not): {', '.join(parts)}; "
            f"{head}{sure}.")


def render(res: dict[str, Any]) -> str:
    lines = [
        "# The paper's comparison with the learning configuration",
        "",
        f"Generated by `{res['command']}` at commit `{res['commit'][:10]}`; machine: "
        + ", ".join(f"{k} {v}" for k, v in res["machine"].items() if k != "loadavg_at_start") + ".",
        "",
        "KLSAC with `config/klsac.yaml`; SB3 SAC, TD3 and DDPG with SB3's defaults plus the same training aids "
        "(`benchmarks/sb3_aids.py`: the same 400 DART demonstrations in the replay buffer, the same BC "
        "pre-training, the same normalised actor loss with its BC term). KLSAC's actor also values its actions "
        "through the UR5's kinematics (`actor.lookahead`, the config's header); the baselines have no such model: "
        "their critics are trained and used as SB3 does. The 400 demonstration episodes count in "
        "the budget: 1,600 training episodes make the paper's 2,000. *Final distance / reward*: the paper's "
        f"Tables 3-4 metrics, the mean of the last {WINDOW} training episodes (stochastic actions), mean ± std "
        "over seeds. *Place success*: deterministic evaluation on 100 held-out layouts, mean ± 95 % CI over seeds "
        "(Student t). *Episodes to threshold*: the first checkpoint (total episodes) at or above the task's bar, "
        "per seed (`-`: not reached). *Core-hours*: the runs' training wall-clock, one core each. "
        "The paper-settings rows are the earlier comparison's (Table 2's hyper-parameters, no demonstrations, "
        "`benchmarks/results/comparison/`), at its episode 2,000; their place success is that comparison's "
        "deterministic evaluation after training (its transfer check with the ground-truth cube, 20 layouts per "
        "seed, reset seeds 100,000 + 1,000 seed + i), their contacts were not recorded.",
        "",
    ]
    for task, t in res["tasks"].items():
        lines += [f"## {t['env_id']} ({t['paper_table']}; bar {t['threshold'] * 100:.0f} %)", "",
                  "| algorithm | seeds | final distance (m) | final reward | place success after demos + BC | "
                  "place success at the end | contacts at the end | episodes to threshold | wall-clock per run (s) "
                  "| core-hours |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for a in t["algorithms"].values():
            if not a["seeds"]:
                lines.append(f"| {a['label']} (learning config) | missing | | | | | | | | |")
                continue
            first, last = min(a["place_success"]), max(a["place_success"])
            c = _pct(a["contacts"][last]) + " %"
            if TASKS[task][1]:
                c += f" (obstacles {_pct(a['obstacle_contacts'][last])} %)"
            hits = " / ".join("-" if h is None else str(h) for h in a["episodes_to_threshold"])
            n_missing = res["seeds"] - len(a["seeds"])
            seeds = ",".join(map(str, a["seeds"])) + (f" ({n_missing} missing)" if n_missing > 0 else "")
            lines.append(
                f"| {a['label']} (learning config) | {seeds} | {a['final_distance']['mean']:.3f} ± "
                f"{a['final_distance']['std']:.3f} | {a['final_reward']['mean']:.0f} ± {a['final_reward']['std']:.0f} "
                f"| {_pct(a['place_success'][first])} % ({first}) | "
                f"{_pct(a['place_success'][last])} % ({last}) | {c} | {hits} | "
                f"{a['wall_s']['mean']:.0f} | {a['core_hours']:.2f} |")
        for algo, row in res.get("paper", {}).get(task, {}).items():
            d, r = row["distance"], row["reward"]
            ok = row.get("success") or {}
            wall = row.get("wall_s") or {}
            ev = row.get("eval_success")
            end = (f"{_pct(ev)} % (after 2,010; {row.get('eval_episodes')} layouts per seed)" if ev else
                   f"{100 * ok.get('mean', math.nan):.1f} % (training episodes, 2,000)")
            ch = row.get("core_hours")
            lines.append(
                f"| {ALGOS[algo]} (paper settings, no demonstrations) | {d.get('n', '?')} | {d['mean']:.3f} ± "
                f"{d['std']:.3f} | {r['mean']:.0f} ± {r['std']:.0f} | n/a (no demonstrations) | "
                f"{end} | not recorded | - | "
                f"{wall.get('mean', math.nan):.0f} | {'' if ch is None else f'{ch:.2f}'} |")
        lines.append("| BMPO | not run: an empty slot (no implementation under this harness) |" + " |" * 8)
        lines += ["", ranking_sentence(t), ""]
    lines += ["Figures (Figs. 2-5 of the paper and the evaluation curve): " +
              ", ".join(f"`{f}`" for f in res["figures"]), ""]
    if res.get("checkpoint_tables"):
        lines += ["Every checkpoint of each algorithm over its seeds (place success, worst seed, grasp, contacts, "
                  "final distances, env steps, wall-clock), with a plot of the same name: " +
                  ", ".join(f"`{f}`" for f in res["checkpoint_tables"]), ""]
    return "\n".join(lines)


def checkpoint_tables(cells: dict[tuple[str, str], list[dict[str, Any]]], out: Path) -> list[str]:
    """One ``learning_success`` table and plot per (task, algorithm) over its seeds'
    cells, ``OUT/<task>_<algo>.{md,png}``: every checkpoint's place success (mean, std,
    worst seed), grasp rate, contacts, final distances, env steps and wall-clock."""
    import learning_success
    from bench_io import atomic_write

    names = []
    for (task, algo), runs in sorted(cells.items()):
        seeds = sorted(r["rows"][0]["seed"] for r in runs if r["rows"])
        merged = {**runs[0], "rows": [row for r in runs for row in r["rows"]],
                  "command": (".venv/bin/python benchmarks/comparison_learning.py run --algos "
                              f"{algo} --tasks {task} --seeds {','.join(map(str, seeds))}")}
        atomic_write(out / f"{task}_{algo}.md", learning_success.render(merged))
        learning_success.plot(merged, out / f"{task}_{algo}.png")
        names.append(f"{task}_{algo}.md")
    return names


def report(args: argparse.Namespace) -> int:
    from bench_io import atomic_write, git_commit, machine

    out = Path(args.out)
    cells = load_cells(out)
    seeds = 5
    tasks = summarise(cells, seeds)
    commit = git_commit()
    res = {"seeds": seeds, "tasks": tasks, "paper": paper_rows(Path(args.paper)), "commit": commit,
           "machine": machine(), "command": ".venv/bin/python benchmarks/comparison_learning.py report",
           "cells": sorted(p.name for p in out.glob("*_s*.json"))}
    res["figures"] = plot(cells, tasks, out)
    res["checkpoint_tables"] = checkpoint_tables(cells, out)
    atomic_write(out / "results.json", json.dumps(res, indent=1, allow_nan=True, default=str))
    atomic_write(out / "results.md", render(res))
    print(out / "results.md")
    return 0

def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train the cells without a result file")
    r.add_argument("--algos", default="klsac,sac,td3,ddpg")
    r.add_argument("--tasks", default="grasp,obstacles")
    r.add_argument("--seeds", default="0,1,2,3,4")
    r.add_argument("--episodes", type=int, default=1600, help="training episodes after the 400 demonstrations")
    r.add_argument("--eval-every", type=int, default=200)
    r.add_argument("--eval-episodes", type=int, default=100)
    r.add_argument("--max-cells", type=int, default=0, help="stop after this many cells (0: all)")
    r.add_argument("--out", default=str(OUT))
    r.add_argument("--save-dir", default=None,
                   help="keep each cell's checkpoints under SAVE_DIR/<task>_<algo>_s<seed> (runs/, not committed)")
    rep = sub.add_parser("report", help="results.{json,md} and figures from the cells present")
    rep.add_argument("--out", default=str(OUT))
    rep.add_argument("--paper", default=str(PAPER))
    args = p.parse_args()
    if args.cmd == "run":
        args.algos = [a for a in args.algos.split(",") if a]
        args.tasks = [t for t in args.tasks.split(",") if t]
        args.seeds = [int(s) for s in args.seeds.split(",") if s]
        bad = [a for a in args.algos if a not in ALGOS] + [t for t in args.tasks if t not in TASKS]
        if bad:
            p.error(f"unknown --algos/--tasks entries {bad} (algos {list(ALGOS)}, tasks {list(TASKS)})")
        return run(args)
    return report(args)


if __name__ == "__main__":
    raise SystemExit(main())
