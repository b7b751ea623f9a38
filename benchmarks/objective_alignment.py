"""Does the objective KLSAC maximises rank policies the way place success does? (issue 13)

The critic estimates, and the actor ascends, the discounted return of Eq. (26)/(27) at the
configured ``critic.gamma``. If a policy that places less has a *higher* discounted return
than one that places more, then an accurate critic moves the actor away from placing, and
no critic fix helps: the objective is what is wrong. This benchmark measures that ranking on
a family of policies evaluated deterministically on the held-out layouts of
``learning_success.py`` (reset seeds ``EVAL_SEED + i``):

* the scripted expert on the true state, and the same expert with Gaussian noise of std
  ``--noise`` added to every action (a family from 100 % placed downwards, seeded per
  episode);
* KLSAC checkpoints (``learning_success.py --save-dir DIR``: ``DIR/seedS/episodeN``), e.g. the
  clone at episode 0 and the decayed actor at episode 500;
* exported models (``models/ur5_grasp``).

For each: place success, grasp rate, contacts, the undiscounted return and ``value_gamma``
(the discounted return-to-go averaged over the visited steps,
``learning_success.evaluate_policy``) at each ``--gamma``. The summary gives the Spearman
correlation over the policies between place success and each value.

Run::

    .venv/bin/python benchmarks/objective_alignment.py [--checkpoints DIR] [--policy NAME=PATH ...]
        [--noise 0.05,0.1,0.2,0.3] [--gamma 0.7,0.99] [--episodes 100] [--obstacles]
        [--out benchmarks/results/objective_alignment]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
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
from learning_success import EVAL_SEED, evaluate_policy  # noqa: E402
from sim2real import _ExpertPolicy, load_policy  # noqa: E402


class NoisyExpert(_ExpertPolicy):
    """The privileged scripted expert with ``N(0, std^2)`` added to each action, clipped to
    [-1, 1]; episode ``k`` (the ``k``-th reset) draws from ``default_rng((seed, k))``."""

    def __init__(self, obstacles: bool, std: float, seed: int = 0) -> None:
        super().__init__(obstacles)
        self.std, self.seed, self.episode = float(std), int(seed), -1
        self.rng = np.random.default_rng((self.seed, 0))

    def reset(self) -> None:
        super().reset()
        self.episode += 1
        self.rng = np.random.default_rng((self.seed, self.episode))

    def predict(self, obs: np.ndarray, deterministic: bool = True, info: dict[str, Any] | None = None) -> np.ndarray:
        a = super().predict(obs, deterministic, info)
        return np.clip(a + self.rng.normal(0.0, self.std, size=a.shape), -1.0, 1.0).astype(np.float32)


def spearman(x: list[float], y: list[float]) -> float:
    """Spearman rank correlation (average ranks for ties); NaN if either side is constant."""
    def ranks(v: list[float]) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        order = np.argsort(a, kind="mergesort")
        r = np.empty(len(a))
        r[order] = np.arange(len(a), dtype=float)
        for val in np.unique(a):  # ties share their mean rank
            tie = a == val
            r[tie] = r[tie].mean()
        return r

    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def evaluate(env: Any, policy: Any, episodes: int, gammas: list[float]) -> dict[str, float]:
    """``evaluate_policy`` with ``value_<g>`` at every gamma, all from the same deterministic
    episodes."""
    row = evaluate_policy(env, policy, episodes, EVAL_SEED, gamma=gammas[0], more_gammas=tuple(gammas[1:]))
    row[f"value_{gammas[0]:g}"] = row.pop("value_gamma")
    return row


def policies(args: argparse.Namespace) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = [("expert", _ExpertPolicy(args.obstacles))]
    out += [(f"expert + noise {s:g}", NoisyExpert(args.obstacles, s)) for s in args.noise]
    if args.checkpoints:
        root = Path(args.checkpoints)
        for seed_dir in sorted(root.glob("seed*")):
            eps = sorted(seed_dir.glob("episode*"), key=lambda p: int(p.name[len("episode"):]))
            out += [(f"KLSAC {seed_dir.name} {p.name}", load_policy(str(p), args.obstacles)) for p in eps]
    for item in args.policy:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"--policy: expected NAME=PATH, got {item!r}")
        out.append((name, load_policy(path, args.obstacles)))
    return out


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    gs = res["gammas"]
    lines = [
        f"# Objective alignment on {res['env']}: does the discounted return rank policies as place success does?",
        "",
        f"Command: `{res['command']}`  ",
        f"Commit {res['commit'][:10]}; machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"torch {m['torch']}; {m['date']}.",
        "",
        f"Deterministic evaluation on {res['episodes']} layouts (reset seeds {EVAL_SEED}..."
        f"{EVAL_SEED + res['episodes'] - 1}, disjoint from training). Return: undiscounted Eq. (26)/(27) "
        "reward per episode (env units, before `critic.reward_scale`); value at gamma: the discounted "
        "return-to-go averaged over the visited steps (what `Q(s, pi(s))` estimates on the policy's own "
        "states). A contact ends the episode, so it forfeits the rest of the return.",
        "",
        "| policy | place | grasp | contacts | return | " + " | ".join(f"value, gamma {g:g}" for g in gs) + " |",
        "|---|---|---|---|---|" + "---|" * len(gs),
    ]
    for r in res["rows"]:
        lines.append(f"| {r['policy']} | {r['place_success']:.2f} | {r['grasp_rate']:.2f} | {r['contacts']:.2f} "
                     f"| {r['return']:.0f} | " + " | ".join(f"{r[f'value_{g:g}']:.1f}" for g in gs) + " |")
    lines += ["", "Spearman over the policies between place success and:", ""]
    lines += [f"- {k}: {v:+.2f}" for k, v in res["spearman"].items()]
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoints", default=None, help="a learning_success.py --save-dir (DIR/seedS/episodeN)")
    p.add_argument("--policy", action="append", default=[], metavar="NAME=PATH",
                   help="a KLSAC checkpoint, an exported model directory or an SB3 .zip (repeatable)")
    p.add_argument("--noise", default="0.05,0.1,0.2,0.3", help="stds of the noisy-expert family ('' for none)")
    p.add_argument("--gamma", default="0.7,0.99", help="discounts of the values (the first: config/klsac.yaml's)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--obstacles", action="store_true")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "objective_alignment")
    args = p.parse_args()
    try:
        args.noise = [float(s) for s in args.noise.split(",") if s.strip()]
        args.gammas = [float(s) for s in args.gamma.split(",") if s.strip()]
    except ValueError as err:
        p.error(f"--noise / --gamma: {err}")
    if not args.gammas or any(not 0.0 <= g < 1.0 for g in args.gammas):
        p.error("--gamma: need one or more values in [0, 1)")
    if any(s < 0 for s in args.noise):
        p.error("--noise: stds must be >= 0")
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    import torch

    torch.set_num_threads(1)
    from ur5_sim_bridge.envs import UR5GraspEnv

    env = UR5GraspEnv(obstacles=args.obstacles)
    rows = []
    for name, pol in policies(args):
        t = time.perf_counter()
        rows.append({"policy": name, **evaluate(env, pol, args.episodes, args.gammas)})
        print(json.dumps({**rows[-1], "wall_s": time.perf_counter() - t}), flush=True)
    env.close()
    place = [r["place_success"] for r in rows]
    res = {
        "env": "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0",
        "episodes": args.episodes, "gammas": args.gammas, "rows": rows,
        "spearman": {"return": spearman(place, [r["return"] for r in rows]),
                     **{f"value, gamma {g:g}": spearman(place, [r[f"value_{g:g}"] for r in rows])
                        for g in args.gammas}},
        "machine": machine(),
        "commit": git_commit(),
        "command": " ".join([".venv/bin/python benchmarks/objective_alignment.py", *sys.argv[1:]]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
