"""Results of the comparison: aggregate run logs -> ``results.json`` -> Markdown + PNG.

``aggregate`` reads every ``log.json`` under ``runs_dir`` and computes the Table 3-4
statistics and binned per-seed learning curves; ``render`` turns ``results.json`` alone
into ``results.md`` and the Fig. 2-5 style plots, so plots can be rebuilt without the
(large, uncommitted) run directories.

Table cells, per task, algorithm and checkpoint episode ``E`` (window ``[E-before,
E+after-1]``, see :class:`~klsac_bench.config.WindowSpec`):

* ``distance``: final ``dist_object_gripper`` of each episode, window mean per seed;
* ``reward``: episode return, window mean per seed;
* ``success``: fraction of successful episodes in the window, per seed;
* ``env_steps`` / ``wall_time``: cumulative environment steps / wall-clock seconds of the
  run at episode ``E``, per seed;

each reported as mean +- std over seeds. Reference policies (expert, random) do not learn:
their cells are the mean over all ``reference_episodes`` episodes of each seed.
"""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from klsac_bench.config import AlgoSpec, BenchConfig
from klsac_bench.context import LOG_NAME
from klsac_bench.episode_log import RunLog, atomic_write_text
from klsac_bench.errors import RunLogError
from klsac_bench.metrics import (
    across_seeds,
    bin_means,
    curve_over_seeds,
    moving_average,
    window_mean,
)
from klsac_bench.runner import run_dir_for

__all__ = [
    "CURVE_METRICS",
    "TABLE_METRICS",
    "aggregate",
    "build_report",
    "render",
    "render_markdown",
    "render_plots",
]

#: table metric -> (episode-log column, row label)
TABLE_METRICS: dict[str, tuple[str, str]] = {
    "distance": ("dist_object_gripper", "Distance (m)"),
    "reward": ("ret", "Reward"),
    "success": ("success", "Success rate"),
    "env_steps": ("env_steps", "Env steps"),
    "wall_time": ("wall_time", "Wall-clock (s)"),
}
_WINDOWED = ("distance", "reward", "success")
_CUMULATIVE = ("env_steps", "wall_time")
#: curve metric -> (episode-log column, y label)
CURVE_METRICS: dict[str, tuple[str, str]] = {
    "distance": ("dist_object_gripper", "final gripper-object distance (m)"),
    "reward": ("ret", "episode reward"),
    "success": ("success", "success rate"),
}
RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
_MAX_CURVE_POINTS = 600


def _load_logs(cfg: BenchConfig, runs_dir: Path, task: str, algo: str) -> list[RunLog | None]:
    logs: list[RunLog | None] = []
    for seed in cfg.seeds:
        path = run_dir_for(runs_dir, task, algo, seed) / LOG_NAME
        try:
            logs.append(RunLog.load(path) if path.exists() else None)
        except RunLogError:
            logs.append(None)
    return logs


def _clean_list(x: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in x]


def _cell_values(log: RunLog | None, metric: str, episode: int, cfg: BenchConfig,
                 stationary: bool) -> float:
    if log is None or log.n_episodes == 0:
        return math.nan
    col = log.column(TABLE_METRICS[metric][0])
    if stationary:
        return float(np.mean(col)) if metric in _WINDOWED else math.nan
    if metric in _WINDOWED:
        return window_mean(col, episode, cfg.window)
    return float(col[episode - 1]) if episode <= col.size else math.nan


def _dict_diff(a: Any, b: Any, prefix: str = "") -> tuple[list[str], list[str]]:
    """Dotted keys whose values differ, and keys present on one side only (recursive)."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        diff: list[str] = []
        extra: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            name = f"{prefix}{k}"
            if k not in a or k not in b:
                extra.append(name)
                continue
            d, e = _dict_diff(a[k], b[k], name + ".")
            diff += d
            extra += e
        return diff, extra
    return ([prefix.rstrip(".")] if a != b else []), []


def _algo_results(cfg: BenchConfig, algo: AlgoSpec, logs: Sequence[RunLog | None]) -> dict[str, Any]:
    ddof = cfg.std_ddof
    out: dict[str, Any] = {
        "label": algo.label,
        "kind": algo.kind,
        "note": algo.note,
        "reference": algo.is_reference,
    }
    if not algo.runnable:
        out["status"] = "placeholder"
        return out
    present = [lg for lg in logs if lg is not None and lg.n_episodes > 0]
    out["status"] = "ok" if present else "missing"
    out["episodes_per_seed"] = [lg.n_episodes if lg else 0 for lg in logs]
    out["hyperparameters"] = present[0].meta.get("adapter") if present else None
    # every seed must have run the same hyper-parameters, or the mean over seeds is
    # meaningless; a key only some seeds recorded (a field added to the code between runs)
    # cannot be compared and is listed apart
    changed: list[int] = []
    unmatched: dict[str, list[str]] = {}
    for seed, lg in zip(cfg.seeds, logs):
        if lg is None or lg.n_episodes == 0:
            continue
        diff, extra = _dict_diff(out["hyperparameters"], lg.meta.get("adapter"))
        if diff:
            changed.append(seed)
        if extra:
            unmatched[str(seed)] = extra
    out["seeds_with_other_hyperparameters"] = changed
    out["hyperparameter_keys_not_in_every_seed"] = unmatched
    table: dict[str, dict[str, Any]] = {}
    for e in cfg.reached_checkpoints():
        table[str(e)] = {
            m: across_seeds([_cell_values(lg, m, e, cfg, algo.is_reference) for lg in logs],
                            ddof).to_dict()
            for m in TABLE_METRICS
        }
    out["table"] = table
    # run totals and the last window of each seed
    def last(lg: RunLog | None, col: str) -> float:
        return float(lg.column(col)[-1]) if lg and lg.n_episodes else math.nan

    def last_window(lg: RunLog | None, col: str) -> float:
        if not lg or lg.n_episodes == 0:
            return math.nan
        return float(np.mean(lg.column(col)[-cfg.window.size:]))

    steps = [last(lg, "env_steps") for lg in logs]
    wall = [last(lg, "wall_time") for lg in logs]
    out["compute_seconds"] = float(sum(w for w in wall if math.isfinite(w)))
    out["totals"] = {
        "episodes": across_seeds([lg.n_episodes if lg else math.nan for lg in logs], ddof).to_dict(),
        "env_steps": across_seeds(steps, ddof).to_dict(),
        "wall_time": across_seeds(wall, ddof).to_dict(),
        "steps_per_second": across_seeds(
            [s / w if w and w > 0 else math.nan for s, w in zip(steps, wall)], ddof).to_dict(),
        "final_distance": across_seeds([last_window(lg, "dist_object_gripper") for lg in logs],
                                       ddof).to_dict(),
        "final_reward": across_seeds([last_window(lg, "ret") for lg in logs], ddof).to_dict(),
        "final_success": across_seeds([last_window(lg, "success") for lg in logs],
                                      ddof).to_dict(),
    }
    # binned per-seed curves (plots are drawn from these)
    longest = max((lg.n_episodes for lg in present), default=0)
    bin_size = max(1, math.ceil(longest / _MAX_CURVE_POINTS))
    curves: dict[str, Any] = {"bin": bin_size}
    for m, (col, _label) in CURVE_METRICS.items():
        curves[m] = [_clean_list(bin_means(lg.column(col), bin_size)) if lg else [] for lg in logs]
    out["curves"] = curves
    # transfer check
    evals = [lg.evaluation if lg else {} for lg in logs]
    if any(evals):
        def ev(src: str, key: str) -> list[float]:
            vals = []
            for e in evals:
                v = (e.get(src) or {}).get(key) if e else None
                vals.append(math.nan if v is None else float(v))
            return vals

        out["transfer"] = {
            "source": next((e.get("source") for e in evals if e), None),
            "episodes": next((e.get("episodes") for e in evals if e), None),
            "gt_success": across_seeds(ev("ground_truth", "success_rate"), ddof).to_dict(),
            "perceived_success": across_seeds(ev("perceived", "success_rate"), ddof).to_dict(),
            "perceived_distance": across_seeds(ev("perceived", "final_distance"), ddof).to_dict(),
            "detection_rate": across_seeds(ev("perceived", "detection_rate"), ddof).to_dict(),
            "estimate_error": across_seeds(ev("perceived", "estimate_error"), ddof).to_dict(),
        }
    return out


def machine_description() -> str:
    """One line naming the CPU, core count, OS and library versions (for the report)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    torch_version: str
    try:
        import torch

        torch_version = str(torch.__version__)
    except ImportError:  # pragma: no cover - torch is a dependency of klsac_core
        torch_version = "n/a"
    return (f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}, torch {torch_version}")


def aggregate(cfg: BenchConfig, runs_dir: str | Path | None = None,
              command: str | None = None) -> dict[str, Any]:
    """Compute the full results mapping (what ``results.json`` holds) from the run logs.

    ``command`` (the invocation that wrote the report) is recorded with the machine.
    """
    root = Path(runs_dir if runs_dir is not None else cfg.runs_dir)
    tasks: dict[str, Any] = {}
    for task in cfg.tasks:
        algos = {a.name: _algo_results(cfg, a, _load_logs(cfg, root, task.name, a.name))
                 for a in cfg.algorithms}
        tasks[task.name] = {"label": task.label, "env_id": task.env_id, "algorithms": algos}
    dropped = [c for c in cfg.checkpoints if c not in cfg.reached_checkpoints()]
    return {
        "format": 1,
        "name": cfg.name,
        "seeds": list(cfg.seeds),
        "episodes": cfg.episodes,
        "episode_steps": cfg.episode_steps,
        "reference_episodes": cfg.reference_episodes,
        "checkpoints": list(cfg.reached_checkpoints()),
        "checkpoints_beyond_budget": dropped,
        "window": {"before": cfg.window.before, "after": cfg.window.after},
        "std_ddof": cfg.std_ddof,
        "plot_smooth": cfg.plot_smooth,
        "command": command,
        "machine": machine_description(),
        "compute_seconds": float(sum(a.get("compute_seconds", 0.0)
                                     for t in tasks.values() for a in t["algorithms"].values())),
        "tasks": tasks,
    }


# -- rendering ------------------------------------------------------------------------------

def _decimals(metric: str, value: float) -> int:
    if metric in ("env_steps", "wall_time"):
        return 0
    if metric == "success":
        return 2
    a = abs(value)
    return 0 if a >= 100 else 2 if a >= 1 else 3


def _fmt(stat: Mapping[str, Any] | None, metric: str, n_seeds: int) -> str:
    if not stat or stat.get("mean") is None:
        return "n/a"
    mean = float(stat["mean"])
    d = _decimals(metric, mean)
    s = f"{mean:.{d}f}"
    if stat.get("std") is not None:
        s += f" ± {float(stat['std']):.{d}f}"
    if stat.get("n", n_seeds) < n_seeds:
        s += f" (n={stat['n']})"
    return s


def render_markdown(results: Mapping[str, Any]) -> str:
    """Tables 3-4 layout (metric x checkpoint rows, one column per algorithm) + summaries."""
    n_seeds = len(results["seeds"])
    w = results["window"]
    lines = [
        f"# KLSAC comparison: {results['name']}",
        "",
        f"{n_seeds} seeds ({', '.join(map(str, results['seeds']))}), budget "
        f"{results['episodes']} training episodes of at most {results['episode_steps']} steps "
        "per run. Cells: mean ± std over seeds "
        f"(ddof={results['std_ddof']}) of per-seed means over the training episodes "
        f"[E-{w['before']}, E+{w['after'] - 1}] around checkpoint episode E "
        f"({w['before'] + w['after']} episodes). Env steps and wall-clock are cumulative at E.",
        "",
    ]
    if results.get("checkpoints_beyond_budget"):
        lines += [f"Checkpoints beyond the budget (not reported): "
                  f"{', '.join(map(str, results['checkpoints_beyond_budget']))}.", ""]
    notes: dict[str, str] = {}
    for task in results["tasks"].values():
        algos = task["algorithms"]
        names = list(algos)
        lines += [f"## {task['label']} (`{task['env_id']}`)", ""]
        lines.append("| Metric | Episode | " + " | ".join(algos[a]["label"] for a in names) + " |")
        lines.append("|---|---|" + "---|" * len(names))
        for metric, (_col, label) in TABLE_METRICS.items():
            for e in results["checkpoints"]:
                cells = []
                for a in names:
                    r = algos[a]
                    if r.get("note"):
                        notes[r["label"]] = r["note"]
                    if r["status"] == "placeholder":
                        cells.append("—")
                        notes.setdefault(r["label"], "not implemented")
                    elif r["reference"] and metric in _CUMULATIVE:
                        cells.append("")
                    else:
                        cells.append(_fmt(r.get("table", {}).get(str(e), {}).get(metric),
                                          metric, n_seeds))
                lines.append(f"| {label} | {e} | " + " | ".join(cells) + " |")
        lines += ["", "Run totals (per run, mean ± std over seeds; final = last "
                  f"{w['before'] + w['after']} episodes):", ""]
        lines.append("| Algorithm | Episodes | Env steps | Wall-clock (s) | Env steps/s | "
                     "Final distance | Final reward | Final success | Transfer success (GT) | "
                     "Transfer success (perception) | Detection rate |")
        lines.append("|---|" + "---|" * 10)
        for a in names:
            r = algos[a]
            if r["status"] == "placeholder":
                continue
            t = r.get("totals", {})
            tr = r.get("transfer", {})
            row = [
                r["label"] + (" (reference)" if r["reference"] else ""),
                _fmt(t.get("episodes"), "env_steps", n_seeds),
                _fmt(t.get("env_steps"), "env_steps", n_seeds),
                _fmt(t.get("wall_time"), "wall_time", n_seeds),
                _fmt(t.get("steps_per_second"), "wall_time", n_seeds),
                _fmt(t.get("final_distance"), "distance", n_seeds),
                _fmt(t.get("final_reward"), "reward", n_seeds),
                _fmt(t.get("final_success"), "success", n_seeds),
                _fmt(tr.get("gt_success"), "success", n_seeds),
                _fmt(tr.get("perceived_success"), "success", n_seeds),
                _fmt(tr.get("detection_rate"), "success", n_seeds),
            ]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    lines += [
        "Reference rows (expert, random) do not learn: their cells are means over all "
        f"{results['reference_episodes']} episodes of each seed, the same at every checkpoint.",
        "",
    ]
    for label, note in notes.items():
        lines += [f"- **{label}**: {note}"]
    lines += ["", *_provenance_lines(results)]
    return "\n".join(lines).rstrip() + "\n"


def _hyperparameter_summary(hp: Mapping[str, Any] | None) -> str:
    if not hp:
        return "n/a"
    if hp.get("kind") == "klsac":
        c = hp.get("hyperparameters") or {}
        k, cr, ac = c.get("kernel", {}), c.get("critic", {}), c.get("actor", {})
        overrides = hp.get("overrides") or {}
        src = (f"config file {overrides['config_file']}" if "config_file" in overrides
               else "KLSACConfig dataclass defaults (not config/klsac.yaml)")
        return (f"{src}, overrides {json.dumps(overrides)}: kernel sigma "
                f"{k.get('sigma')}, mu {k.get('mu')}, max_size {k.get('max_size')}, "
                f"dictionary {k.get('dictionary')}; critic {cr.get('form')}/{cr.get('data')}, "
                f"batch {cr.get('batch_size')}, ridge {cr.get('ridge')}, reward_scale "
                f"{cr.get('reward_scale')}; actor update_delay {ac.get('update_delay')}")
    inner = hp.get("hyperparameters") or {}
    keep = {k: v for k, v in inner.items() if k not in ("stable_baselines3", "torch")}
    return json.dumps(keep, sort_keys=True)


def _provenance_lines(results: Mapping[str, Any]) -> list[str]:
    """How the numbers were produced: command, machine, compute, hyper-parameters per run."""
    hours = float(results.get("compute_seconds") or 0.0) / 3600.0
    lines = [
        "## Provenance",
        "",
        f"- Report written by: `{results.get('command') or 'n/a'}`",
        f"- Machine: {results.get('machine') or 'n/a'}",
        f"- Compute: {hours:.1f} core-hours summed over all runs (each run is one process "
        "with one torch/BLAS thread).",
    ]
    seen: set[str] = set()
    for task in results["tasks"].values():
        for r in task["algorithms"].values():
            if r.get("status") != "ok" or r.get("reference") or r["label"] in seen:
                continue
            seen.add(r["label"])
            lines.append(f"- {r['label']} hyper-parameters: {_hyperparameter_summary(r.get('hyperparameters'))}")
    for task in results["tasks"].values():
        for r in task["algorithms"].values():
            bad = r.get("seeds_with_other_hyperparameters") or []
            if bad:
                lines.append(f"- **WARNING** ({task['label']}, {r['label']}): seeds "
                             f"{', '.join(map(str, bad))} ran other hyper-parameters than the "
                             "first seed; their mean over seeds mixes configurations.")
            extra = r.get("hyperparameter_keys_not_in_every_seed") or {}
            if extra:
                keys = sorted({k for ks in extra.values() for k in ks})
                lines.append(f"- {task['label']}, {r['label']}: seeds "
                             f"{', '.join(sorted(extra))} and the first seed did not record the "
                             f"same keys ({', '.join(keys)}: a field added to the code between "
                             "runs); every key both recorded is equal.")
    return lines


def render_plots(results: Mapping[str, Any], out_dir: Path) -> list[Path]:
    """Figs. 2-5: per task, distance and reward vs training episode (mean ± std band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    smooth = int(results.get("plot_smooth", 1))
    for task_name, task in results["tasks"].items():
        for metric in ("distance", "reward", "success"):
            fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
            for i, (_name, r) in enumerate(task["algorithms"].items()):
                if r["status"] != "ok":
                    continue
                color = f"C{i % 10}"
                curves = r["curves"]
                per_seed = [np.asarray(c, dtype=float) for c in curves[metric] if c]
                if r["reference"]:
                    level = float(np.mean([c.mean() for c in per_seed]))
                    ax.axhline(level, color=color, ls="--", lw=1.2, label=f"{r['label']} (ref.)")
                    continue
                b = int(curves["bin"])
                width = max(1, round(smooth / b))
                mean, std, _ = curve_over_seeds([moving_average(c, width) for c in per_seed])
                x = (np.arange(mean.size) + 1) * b
                ax.plot(x, mean, color=color, lw=1.5, label=r["label"])
                std = np.nan_to_num(std)
                ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, lw=0)
            ax.set_xlabel("training episode")
            ax.set_ylabel(CURVE_METRICS[metric][1])
            ax.set_title(f"{task['label']}: {metric} (mean ± std over seeds, "
                         f"moving average {smooth} ep.)", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            fig.tight_layout()
            path = out_dir / f"{metric}_{task_name}.png"
            fig.savefig(path)
            plt.close(fig)
            paths.append(path)
    return paths


def render(results: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write ``results.md`` and the PNG plots for ``results`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / RESULTS_MD, render_markdown(results))
    return [out / RESULTS_MD, *render_plots(results, out)]


def build_report(cfg: BenchConfig | None, out_dir: str | Path,
                 runs_dir: str | Path | None = None, command: str | None = None) -> list[Path]:
    """Aggregate the logs (when ``cfg`` is given) into ``results.json``, then render.

    With ``cfg=None`` the existing ``results.json`` in ``out_dir`` is re-rendered.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg is not None:
        results = aggregate(cfg, runs_dir, command)
        atomic_write_text(out / RESULTS_JSON, json.dumps(results, indent=1, allow_nan=False))
    else:
        results = json.loads((out / RESULTS_JSON).read_text())
    return [out / RESULTS_JSON, *render(results, out)]
