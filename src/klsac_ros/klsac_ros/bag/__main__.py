"""``python -m klsac_ros.bag {record,play,info,repair,regress,train,dataset,rollout}``.

``rollout`` writes simulated episodes of the scripted expert (with DART action noise) as a
bag in sim_node's topic layout: the demonstrations ``trainer_node demo_bags:=`` loads.

Each subcommand's defaults come from ``config/bag.yaml`` (``--config`` to choose another
file); flags override them. Exit codes: 0 ok, 1 failed check (e.g. ``regress`` over its
threshold, ``info`` of a damaged bag), 2 usage or bad input (the message names it).
"""

from __future__ import annotations

import os

# One BLAS/OpenMP thread unless told otherwise: on this project's 2-core machines the
# critic's small dense solves run ~6x faster single-threaded (and many times faster when
# other processes compete for the cores). Must be set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from .errors import BagError  # noqa: E402
from .options import PlayOptions, RecordOptions, find_config, load_config  # noqa: E402

__all__ = ["main", "build_parser"]


def _remap(items: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise SystemExit(f"--remap expects FROM:=TO, got {item!r}")
        out[src] = dst
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m klsac_ros.bag", description=__doc__.split("\n")[0])
    parser.add_argument("--config", help="bag.yaml with defaults (default: ./config/bag.yaml)")
    sub = parser.add_subparsers(dest="command", required=True)

    rec = sub.add_parser("record", help="record topics to a rosbag2 bag (MCAP by default)")
    rec.add_argument("topics", nargs="*", help="topics (default: the KLSAC topics of bag.yaml)")
    rec.add_argument("-o", "--output", type=Path, help="bag folder to create (must not exist)")
    rec.add_argument("-a", "--all", dest="all_topics", action="store_true", help="every topic")
    rec.add_argument("-e", "--regex", help="also record topics matching this regex")
    rec.add_argument("-x", "--exclude", help="never record topics matching this regex")
    rec.add_argument("--add", nargs="+", default=[], help="record these on top of the defaults")
    rec.add_argument("--cameras", action="store_true", help="also record the camera topics")
    rec.add_argument("-s", "--storage", choices=["mcap", "sqlite3"])
    rec.add_argument("--compression", choices=["none", "zstd", "lz4"])
    rec.add_argument("--chunk-size", type=int, help="MCAP chunk size in bytes")
    rec.add_argument("--flush-period", type=float, help="s between flushes (crash-loss bound)")
    rec.add_argument("--poll-period", type=float, help="s between graph polls")
    rec.add_argument("--qos-depth", type=int)
    rec.add_argument("-d", "--max-duration", type=float, help="stop after this many s")
    rec.add_argument("--max-messages", type=int, help="stop after this many messages")

    play = sub.add_parser("play", help="replay a bag with its recorded timing")
    play.add_argument("bag", type=Path)
    play.add_argument("-r", "--rate", type=float)
    play.add_argument("--start-offset", type=float, help="s into the bag to start at")
    play.add_argument("--duration", type=float, help="s of bag time to play")
    play.add_argument("-l", "--loop", action="store_true")
    play.add_argument("--topics", nargs="+", help="replay only these topics")
    play.add_argument("--remap", nargs="+", default=[], help="FROM:=TO topic remappings")
    play.add_argument("--clock", dest="clock_rate", type=float, nargs="?", const=100.0,
                      help="publish /clock at this rate in Hz (default 100 when given)")
    play.add_argument("--delay", type=float, help="s to wait before the first message")
    play.add_argument("--wait-for-subscribers", type=float,
                      help="wait up to this many s for a subscriber on every topic")
    play.add_argument("--qos-depth", type=int)

    info = sub.add_parser("info", help="what a bag holds (damaged bags: what is readable)")
    info.add_argument("bag", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--verify", action="store_true", help="read every message")

    rep = sub.add_parser("repair", help="rewrite the readable part of a damaged bag")
    rep.add_argument("bag", type=Path)
    rep.add_argument("-o", "--output", type=Path, help="new bag (default: <bag>_repaired)")
    rep.add_argument("-s", "--storage", choices=["mcap", "sqlite3"], default="mcap")

    reg = sub.add_parser("regress", help="compare a checkpoint's actions with a bag's commands")
    reg.add_argument("bag", type=Path)
    reg.add_argument("--checkpoint", required=True, type=Path, help="klsac_core checkpoint dir")
    reg.add_argument("--env-config", type=Path, help="ur5_sim_bridge EnvConfig YAML (action scale)")
    reg.add_argument("--source", choices=["auto", "increments", "transitions", "topics"],
                     default="auto", help="where (observation, recorded action) pairs come from")
    reg.add_argument("--json", dest="json_out", type=Path, help="also write the report here")
    reg.add_argument("--max-mae", type=float, help="exit 1 if any joint's MAE exceeds this")
    reg.add_argument("--stochastic", action="store_true", help="sample instead of the mean")

    tr = sub.add_parser("train", help="train KLSAC offline from bags, then evaluate in sim")
    tr.add_argument("--bag", required=True, type=Path, nargs="+", help="bag(s) to learn from")
    tr.add_argument("--config", dest="train_config", type=Path,
                    help="KLSAC config YAML (default: config/klsac.yaml if present, else defaults)")
    tr.add_argument("--out", required=True, type=Path, help="checkpoint dir to write")
    tr.add_argument("--steps", type=int, help="scheduled updates (default: bag.yaml train.steps)")
    tr.add_argument("--seed", type=int)
    tr.add_argument("--source", choices=["auto", "transitions", "topics"], default="auto")
    tr.add_argument("--task", choices=["auto", "grasp", "obstacles"], default="auto",
                    help="expected task (auto: from the bag's observation size)")
    tr.add_argument("--env-config", type=Path, help="ur5_sim_bridge EnvConfig YAML")
    tr.add_argument("--eval-episodes", type=int,
                    help="evaluate the result (and a random policy) in simulation")

    ro = sub.add_parser("rollout", help="write scripted-expert demonstration episodes as a bag (sim_node topics)")
    ro.add_argument("-o", "--output", required=True, type=Path, help="bag directory to create (must not exist)")
    ro.add_argument("--episodes", type=int, default=400, help="demonstration episodes (config/klsac.yaml: 400)")
    ro.add_argument("--noise", type=float, default=0.1, help="std of the action noise (DART; 0 = the expert)")
    ro.add_argument("--seed", type=int, default=500_000, help="reset seed of the first episode (then +1 each)")
    ro.add_argument("--obstacles", action="store_true", help="the obstacle task")
    ro.add_argument("--env-config", type=Path, help="ur5_sim_bridge EnvConfig YAML")

    ds = sub.add_parser("dataset", help="export a bag's transitions as an .npz dataset")
    ds.add_argument("bag", type=Path, nargs="+")
    ds.add_argument("-o", "--output", required=True, type=Path)
    ds.add_argument("--source", choices=["auto", "transitions", "topics"], default="auto")
    ds.add_argument("--task", choices=["auto", "grasp", "obstacles"], default="auto")
    ds.add_argument("--env-config", type=Path, help="ur5_sim_bridge EnvConfig YAML")
    return parser


def _fill(cls: Any, section: dict[str, Any], args: argparse.Namespace, **extra: Any) -> Any:
    """Dataclass from config-section defaults, overridden by given flags."""
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {k: v for k, v in section.items() if k in names}
    for name in names - set(extra):
        value = getattr(args, name, None)
        if value is not None and value is not False:
            values[name] = value
    values.update({k: v for k, v in extra.items() if v is not None})
    return cls(**values)


def _cmd_record(args: argparse.Namespace, config: dict[str, Any]) -> int:
    from .recorder import run_record

    section = dict(config.get("record") or {})
    topics = list(args.topics) or list(section.get("topics") or RecordOptions().topics)
    topics += [t for t in args.add if t not in topics]
    options = _fill(RecordOptions, section, args, topics=topics)
    return run_record(options)


def _cmd_play(args: argparse.Namespace, config: dict[str, Any]) -> int:
    from .player import run_play

    section = dict(config.get("play") or {})
    options = _fill(PlayOptions, section, args, bag=args.bag, remap=_remap(args.remap) or None)
    stats = run_play(options)
    print(json.dumps(stats.summary(), indent=2))
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    from .offline import load_env_config_or_default
    from .rollouts import EpisodeSpec, write_rollout_bag

    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if not args.noise >= 0:
        raise ValueError(f"--noise: must be >= 0, got {args.noise}")
    behaviour = "noisy" if args.noise > 0 else "expert"
    specs = [EpisodeSpec(behaviour, args.noise, seed=args.seed + i) for i in range(args.episodes)]
    res = write_rollout_bag(args.output, specs, env_config=load_env_config_or_default(args.env_config),
                            obstacles=args.obstacles, rng_seed=args.seed)
    print(json.dumps({"bag": str(args.output), "episodes": args.episodes, "steps": res["steps"],
                      "placed": int(sum(res["successes"]))}))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from .info import bag_info, format_info

    info = bag_info(args.bag, verify=args.verify)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0 if info["ok"] and not info["problems"] else 1


def _cmd_repair(args: argparse.Namespace) -> int:
    from .repair import dump_report, repair

    result = repair(args.bag, args.output, storage=args.storage)
    out = args.output or args.bag.with_name(args.bag.name + "_repaired")
    print(dump_report(result).rstrip())
    print(f"wrote {out}")
    return 0


def _cmd_regress(args: argparse.Namespace) -> int:
    from .regress import run_regress

    return run_regress(
        args.bag,
        args.checkpoint,
        env_config_path=args.env_config,
        source=args.source,
        json_path=args.json_out,
        max_mae=args.max_mae,
        deterministic=not args.stochastic,
    )


def _cmd_train(args: argparse.Namespace, config: dict[str, Any]) -> int:
    from .offline import run_train

    section = dict(config.get("train") or {})
    klsac = args.train_config
    if klsac is None and Path("config/klsac.yaml").is_file():
        klsac = Path("config/klsac.yaml")
    return run_train(
        args.bag,
        config_path=klsac,
        out=args.out,
        steps=args.steps if args.steps is not None else int(section.get("steps", 2000)),
        seed=args.seed if args.seed is not None else int(section.get("seed", 0)),
        source=args.source,
        task_name=args.task,
        env_config_path=args.env_config,
        eval_episodes=(args.eval_episodes if args.eval_episodes is not None
                       else int(section.get("eval_episodes", 0))),
        overrides=section.get("klsac_overrides") or {},
        regulariser={k: section[k] for k in ("bc_weight", "q_weight", "critic_every") if k in section},
    )


def _cmd_dataset(args: argparse.Namespace) -> int:
    from .offline import run_export

    return run_export(args.bag, args.output, source=args.source, task_name=args.task,
                      env_config_path=args.env_config)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m klsac_ros.bag`` (console script ``bag``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "record":
            return _cmd_record(args, load_config(find_config(args.config)))
        if args.command == "play":
            return _cmd_play(args, load_config(find_config(args.config)))
        if args.command == "info":
            return _cmd_info(args)
        if args.command == "repair":
            return _cmd_repair(args)
        if args.command == "regress":
            return _cmd_regress(args)
        if args.command == "train":
            return _cmd_train(args, load_config(find_config(args.config)))
        if args.command == "dataset":
            return _cmd_dataset(args)
        if args.command == "rollout":
            return _cmd_rollout(args)
    except BagError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
