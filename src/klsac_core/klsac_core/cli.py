"""Command line: ``klsac train`` / ``klsac eval`` (also ``python -m klsac_core.cli``).

Example::

    klsac train --env klsac/UR5Grasp-v0 --env-module ur5_sim_bridge.envs \\
        --config config/klsac.yaml --episodes 2000 --seed 0 --out runs/ur5

When the config asks for demonstrations (``agent.demo_episodes > 0``), ``--demonstrator
MODULE:CALLABLE`` names a function ``env -> demonstrator`` (default: ``make_demonstrator`` of
the first ``--env-module`` that has one, e.g. ``ur5_sim_bridge.envs.make_demonstrator``, the
scripted expert).

Writes ``OUT/checkpoint/`` (full agent checkpoint, see ``KLSAC.save``),
``OUT/episodes.jsonl`` (one :class:`~klsac_core.training.EpisodeStats` per line),
``OUT/updates.csv`` (one :class:`~klsac_core.agent.UpdateStats` per update: critic residual,
Q mean, actor loss, alpha, entropy, BC loss, Q/entropy ratio, ...), the same scalars and
the episode returns/successes as TensorBoard event files in ``OUT/tensorboard/`` (step =
env steps; ``tensorboard --logdir OUT/tensorboard``) and ``OUT/summary.json``.
"""

from __future__ import annotations

import os

# Small dense solves run faster single-threaded, and BLAS thread pools thrash on a
# shared 2-core machine; only effective when numpy has not been imported yet.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from .checkpoint import load_signing_key, read_checkpoint, sign_checkpoint  # noqa: E402
from .errors import CheckpointError  # noqa: E402

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="klsac", description="KLSAC training / evaluation")
    sub = parser.add_subparsers(dest="command", required=True)
    tr = sub.add_parser("train", help="train a KLSAC agent on a gymnasium env")
    tr.add_argument("--env", required=True, help="gymnasium env id")
    tr.add_argument("--config", default="config/klsac.yaml", help="YAML config (key 'klsac')")
    tr.add_argument("--episodes", type=int, required=True)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", required=True, help="output directory")
    tr.add_argument("--env-module", action="append", default=[],
                    help="module imported before gymnasium.make (registers envs); repeatable")
    tr.add_argument("--save-every", type=int, default=0, help="checkpoint every N episodes (0: end only)")
    tr.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint if present")
    tr.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    tr.add_argument("--demonstrator", default=None, metavar="MODULE:CALLABLE",
                    help="env -> demonstrator, used when the config asks for demonstrations "
                         "(default: make_demonstrator of an --env-module)")
    tr.add_argument("--no-progress", action="store_true", help="disable the progress bar")
    ev = sub.add_parser("eval", help="evaluate a checkpoint's deterministic policy")
    ev.add_argument("--env", required=True)
    ev.add_argument("--checkpoint", required=True)
    ev.add_argument("--episodes", type=int, default=10)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--env-module", action="append", default=[])
    ex = sub.add_parser("export", help="write an inference-only model directory (policy + provenance)")
    ex.add_argument("--checkpoint", required=True, help="agent checkpoint directory (KLSAC.save)")
    ex.add_argument("--out", required=True, help="model directory to write, e.g. models/ur5_grasp")
    ex.add_argument("--provenance", required=True, help="JSON file: command, commit, seed, config, evaluation")
    ex.add_argument("--key-file", default=None, help="sign the model (HMAC-SHA256 of its manifest) with this key; "
                    "policy_node signing_key_file then refuses anything else")
    sg = sub.add_parser("sign", help="sign a checkpoint or model directory (HMAC-SHA256 of its manifest)")
    sg.add_argument("--checkpoint", required=True, help="checkpoint or model directory")
    sg.add_argument("--key-file", required=True, help="file holding the key (>= 16 bytes)")
    vf = sub.add_parser("verify", help="verify a checkpoint's files (and, with --key-file, its signature)")
    vf.add_argument("--checkpoint", required=True)
    vf.add_argument("--key-file", default=None)
    # The comparison harness sits above this package (it needs the simulator and SB3): it
    # is the ``klsac-bench`` console script of the ``klsac_bench`` package. ``klsac bench``
    # only says so (an import of it from here would be an upward arrow).
    sub.add_parser("bench", help="moved: the comparison harness is `klsac-bench` (package klsac_bench)")
    return parser


def _stats_dict(st: Any) -> dict[str, Any]:
    d = dataclasses.asdict(st)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def _make_env(env_id: str, modules: list[str]) -> Any:
    import gymnasium as gym

    for mod in modules:
        importlib.import_module(mod)
    return gym.make(env_id)


def _demonstrator(spec: str | None, modules: list[str], env: Any) -> Any:
    """The demonstrator ``MODULE:CALLABLE(env)``, or ``make_demonstrator(env)`` of the first
    env module that defines it.

    Raises:
        ValueError: malformed spec, or no demonstrator can be found.
    """
    if spec is not None:
        mod, sep, attr = spec.partition(":")
        if not sep or not mod or not attr:
            raise ValueError(f"--demonstrator: expected MODULE:CALLABLE, got {spec!r}")
        try:
            factory = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as err:
            raise ValueError(f"--demonstrator: cannot load {spec!r} ({err})") from err
        return factory(env)
    for mod in modules:
        factory = getattr(importlib.import_module(mod), "make_demonstrator", None)
        if factory is not None:
            return factory(env)
    raise ValueError("agent.demo_episodes: the config asks for demonstrations; pass --demonstrator "
                     "MODULE:CALLABLE (or an --env-module with make_demonstrator)")


def _train(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from .agent import KLSAC, UpdateStats
    from .config import load_config
    from .eventlog import ScalarEventWriter
    from .training import episode_scalars, train, update_scalars

    torch.set_num_threads(max(1, args.threads))
    config = load_config(args.config)
    env = _make_env(args.env, args.env_module)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "checkpoint"
    if args.resume and ckpt.exists():
        agent = KLSAC.load(ckpt)
    else:
        agent = KLSAC(env.observation_space, env.action_space, config, seed=args.seed)
    demonstrator = None
    if agent.config.agent.demo_episodes > 0 and agent.demo_episodes == 0:
        demonstrator = _demonstrator(args.demonstrator, args.env_module, env)
    t_start = time.perf_counter()
    bar = tqdm(total=args.episodes, disable=args.no_progress, unit="ep", dynamic_ncols=True)
    returns: list[float] = []
    successes: list[bool] = []
    import csv

    fields = [f.name for f in dataclasses.fields(UpdateStats)]
    updates_path = out / "updates.csv"
    new_csv = not updates_path.exists() or updates_path.stat().st_size == 0
    with open(out / "episodes.jsonl", "a", encoding="utf-8") as log, \
            open(updates_path, "a", encoding="utf-8", newline="") as updates_file, \
            ScalarEventWriter(out / "tensorboard") as events:
        updates = csv.DictWriter(updates_file, fieldnames=fields)
        if new_csv:
            updates.writeheader()

        def on_update(st: Any) -> None:
            row = dataclasses.asdict(st)
            updates.writerow(row)
            events.add(st.env_steps, update_scalars(st))

        def callback(st: Any) -> None:
            log.write(json.dumps(_stats_dict(st)) + "\n")
            log.flush()
            events.add(agent.env_steps, episode_scalars(st))
            returns.append(st.episode_return)
            if st.success is not None:
                successes.append(bool(st.success))
            recent = returns[-20:]
            post = {"ret": f"{sum(recent) / len(recent):.1f}", "d": st.dictionary_size,
                    "alpha": f"{st.alpha:.3f}"}
            if successes:
                post["succ"] = f"{sum(successes[-20:]) / len(successes[-20:]):.2f}"
            bar.set_postfix(post)
            bar.update(1)
            if args.save_every and (st.episode + 1) % args.save_every == 0:
                agent.save(ckpt)

        # resumed runs must not re-seed the env to the first episode's state
        train(env, agent, args.episodes, callback=callback, seed=None if args.resume else args.seed,
              demonstrator=demonstrator, update_callback=on_update)
    bar.close()
    agent.save(ckpt)
    summary = {
        "env": args.env, "episodes": len(returns), "demo_episodes": agent.demo_episodes,
        "env_steps": agent.env_steps,
        "wall_time": time.perf_counter() - t_start,
        "mean_return_last20": sum(returns[-20:]) / max(1, len(returns[-20:])),
        "success_rate_last20": (sum(successes[-20:]) / len(successes[-20:])) if successes else None,
        "dictionary_size": len(agent.dictionary), "alpha": agent.alpha, "checkpoint": str(ckpt),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    print(json.dumps(summary))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from .policy import ActorPolicy
    from .training import evaluate

    env = _make_env(args.env, args.env_module)
    policy = ActorPolicy.from_checkpoint(args.checkpoint)
    stats = evaluate(env, policy, args.episodes, seed=args.seed)
    for st in stats:
        print(json.dumps(_stats_dict(st)))
    return 0


def _export(args: argparse.Namespace) -> int:
    from .policy import export_policy

    try:
        provenance = json.loads(Path(args.provenance).read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"--provenance: {args.provenance} is not JSON ({err})") from err
    if not isinstance(provenance, dict):
        raise ValueError(f"--provenance: {args.provenance} must hold a JSON object")
    out = export_policy(args.checkpoint, args.out, provenance)
    if args.key_file:
        sign_checkpoint(out, load_signing_key(args.key_file))
    print(out)
    return 0


def _sign(args: argparse.Namespace) -> int:
    print(sign_checkpoint(args.checkpoint, load_signing_key(args.key_file)))
    return 0


def _verify(args: argparse.Namespace) -> int:
    files = read_checkpoint(args.checkpoint, key=load_signing_key(args.key_file) if args.key_file else None)
    print(f"{args.checkpoint}: {len(files)} files verified" + (", signature valid" if args.key_file else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``klsac`` console script."""
    raw = sys.argv[1:] if argv is None else list(argv)
    if raw[:1] == ["bench"]:
        print("klsac: the comparison harness moved to its own package: run `klsac-bench ...` "
              "(bin/klsac-run klsac_bench klsac-bench ..., or python -m klsac_bench ...); docs/benchmark.md",
              file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            return _train(args)
        if args.command == "export":
            return _export(args)
        if args.command == "sign":
            return _sign(args)
        if args.command == "verify":
            return _verify(args)
        return _eval(args)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"klsac: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
