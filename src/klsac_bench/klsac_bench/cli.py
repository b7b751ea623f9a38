"""Command line of the benchmark: ``klsac-bench {run,report,throughput}`` (console script;
``bin/klsac-run klsac_bench klsac-bench ...``) or ``python -m klsac_bench ...``.

``add_bench_commands(subparsers)`` registers the commands under any parser, ``main(argv)``
is the stand-alone entry.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["add_bench_commands", "build_parser", "main"]


def _csv(text: str) -> list[str]:
    return [t for t in (s.strip() for s in text.split(",")) if t]


def _load(args: argparse.Namespace):  # noqa: ANN202 - BenchConfig, imported lazily
    from klsac_bench.config import load_bench_config

    cfg = load_bench_config(args.config)
    changes: dict[str, Any] = {}
    if getattr(args, "workers", None) is not None:
        changes["workers"] = args.workers
    if getattr(args, "episodes", None) is not None:
        changes["episodes"] = args.episodes
    if getattr(args, "seeds", None):
        changes["seeds"] = tuple(int(s) for s in _csv(args.seeds))
    if getattr(args, "runs_dir", None):
        changes["runs_dir"] = args.runs_dir
    return dataclasses.replace(cfg, **changes) if changes else cfg


def _command() -> str:
    """The invocation, for the report's provenance (``python -m klsac_bench ...``)."""
    prog = Path(sys.argv[0]).name if sys.argv else "klsac-bench"
    if prog in ("__main__.py", "-m", "-c", ""):
        prog = "python -m klsac_bench"
    return " ".join([prog, shlex.join(sys.argv[1:])])


def _cmd_run(args: argparse.Namespace) -> int:
    from klsac_bench.report import build_report
    from klsac_bench.runner import run_all

    cfg = _load(args)
    results = run_all(
        cfg,
        only_tasks=_csv(args.tasks) if args.tasks else None,
        only_algos=_csv(args.algos) if args.algos else None,
        show_progress=not args.no_progress,
    )
    failed = [r for r in results if not r.ok]
    for r in failed:
        print(f"FAILED {r.key}:\n{r.error}", file=sys.stderr)
    ran = [r for r in results if r.ok and not r.skipped]
    print(f"{len(ran)} runs done, {len(results) - len(ran) - len(failed)} skipped "
          f"(already complete), {len(failed)} failed")
    if not args.no_report:
        for p in build_report(cfg, args.out, command=_command()):
            print(p)
    return 1 if failed else 0


def _cmd_report(args: argparse.Namespace) -> int:
    from klsac_bench.report import build_report

    cfg = _load(args) if args.config else None
    for p in build_report(cfg, args.out, command=_command()):
        print(p)
    return 0


def _cmd_throughput(args: argparse.Namespace) -> int:
    """Train each algorithm briefly in this process (one torch thread) and time it."""
    from klsac_bench.episode_log import RunLog
    from klsac_bench.runner import plan_jobs, run_job

    cfg = _load(args)
    cfg = dataclasses.replace(cfg, seeds=(cfg.seeds[0],), episodes=args.episodes,
                              reference_episodes=args.episodes, checkpoint_every=args.episodes,
                              transfer=dataclasses.replace(cfg.transfer, enabled=False))
    algos = _csv(args.algos) if args.algos else None
    rows = []
    with tempfile.TemporaryDirectory(prefix="klsac_bench_tp_") as tmp:
        for job in plan_jobs(cfg, tmp):
            if job.task.name != (args.task or cfg.tasks[0].name):
                continue
            if algos and job.algo.name not in algos:
                continue
            run_job(job)
            log = RunLog.load(Path(job.run_dir) / "log.json")
            steps, wall = log.column("env_steps"), log.column("wall_time")
            h = len(steps) // 2
            steady = (steps[-1] - steps[h]) / max(wall[-1] - wall[h], 1e-9)
            rows.append({"algo": job.algo.name, "task": job.task.name,
                         "env_steps": int(steps[-1]), "wall_s": round(float(wall[-1]), 2),
                         "steps_per_s": round(float(steps[-1] / wall[-1]), 1),
                         "steady_steps_per_s": round(float(steady), 1)})
            print(json.dumps(rows[-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def add_bench_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``run``, ``report`` and ``throughput`` on ``sub``."""
    run = sub.add_parser("run", help="train/evaluate every pending run, then write the report")
    run.add_argument("--config", required=True, help="bench YAML (config/bench.yaml)")
    run.add_argument("--out", required=True, help="results directory (JSON, Markdown, PNG)")
    run.add_argument("--runs-dir", help="override runs_dir (logs + checkpoints)")
    run.add_argument("--workers", type=int, help="override workers (0 = in-process)")
    run.add_argument("--episodes", type=int, help="override the episode budget")
    run.add_argument("--seeds", help="override seeds, comma-separated")
    run.add_argument("--tasks", help="only these task names, comma-separated")
    run.add_argument("--algos", help="only these algorithm names, comma-separated")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--no-report", action="store_true", help="skip writing the report")
    run.set_defaults(func=_cmd_run)

    rep = sub.add_parser("report", help="rebuild results.json/.md and plots")
    rep.add_argument("--config", help="bench YAML; without it, re-render <out>/results.json")
    rep.add_argument("--out", required=True)
    rep.add_argument("--runs-dir")
    rep.add_argument("--episodes", type=int)
    rep.add_argument("--seeds")
    rep.set_defaults(func=_cmd_report)

    tp = sub.add_parser("throughput", help="measure env steps/s per algorithm (one core)")
    tp.add_argument("--config", required=True)
    tp.add_argument("--task", help="task name (default: the first)")
    tp.add_argument("--algos", help="comma-separated (default: all runnable)")
    tp.add_argument("--episodes", type=int, default=100, help="training episodes per algorithm")
    tp.add_argument("--json", help="also write the rows to this file")
    tp.set_defaults(func=_cmd_throughput)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m klsac_bench",
        description="KLSAC vs SAC/TD3/DDPG comparison (Tables 3-4, Figs. 2-5 of Lan et al. 2023)",
    )
    add_bench_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))
