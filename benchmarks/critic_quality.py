"""Offline quality of the KLSAC critic on a real UR5 replay buffer.

Writes ``benchmarks/results/critic_quality.json`` and ``critic_quality.md``.

Run (after a comparison run has left its checkpoints under ``runs/bench``)::

    .venv/bin/python benchmarks/critic_quality.py \
        --checkpoint runs/bench/ur5_comparison/grasp/klsac/seed_0/ckpt_0002010/agent

For one agent checkpoint (its replay buffer, actor and temperature), the critic is re-fit
on 80 % of the episodes and scored on the other 20 % (``klsac_core.diagnostics``): the
held-out relative soft Bellman residual, the correlation of Q with the held-out
Monte-Carlo return and with the reward, and mean Q of terminal (collision) vs other
transitions. Representations compared on the same data:

* the agent's own dictionary and normaliser: its trained weights, the whole-split fit
  (``critic.data: buffer``) and a single 256-sample batch fit (``critic.data: batch``);
* rebuilt dictionaries with states normalised by the declared bounds or by the data's
  range (``agent.obs_bounds: data``) for several kernel widths.

This is a diagnostic, not a speed benchmark; timings are not reported.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "klsac_core"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import atomic_write, machine  # noqa: E402

from klsac_core.agent import KLSAC  # noqa: E402
from klsac_core.diagnostics import CriticQuality, critic_quality  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def run(checkpoint: Path, sigmas: list[float], max_size: int, seed: int) -> dict:
    agent = KLSAC.load(checkpoint)
    rows: list[dict] = []

    def add(group: str, qs: list[CriticQuality]) -> None:
        for q in qs:
            rows.append({"representation": group, **q.to_dict()})

    sigma0 = agent.config.kernel.sigma
    add(f"agent's dictionary (declared bounds, sigma {sigma0:g})",
        critic_quality(agent, ridges=(1e-4, 1e-3, 1e-2), batch_size=256, seed=seed))
    for bounds in ("declared", "data"):
        for sigma in sigmas:
            add(f"rebuilt, {bounds} bounds, sigma {sigma:g}",
                critic_quality(agent, representation="rebuilt", obs_bounds=bounds, sigma=sigma,
                               mu=0.05, max_size=max_size, ridges=(1e-4, 1e-3), seed=seed))
    cfg = agent.config
    return {
        "checkpoint": str(checkpoint),
        "buffer_transitions": len(agent.buffer),
        "agent": {"env_steps": agent.env_steps, "episodes": agent.episodes, "alpha": agent.alpha,
                  "sigma": sigma0, "mu": cfg.kernel.mu, "atoms": len(agent.dictionary),
                  "reward_scale": cfg.critic.reward_scale, "critic_data": cfg.critic.data,
                  "obs_bounds": cfg.agent.obs_bounds},
        "split": {"test_fraction": 0.2, "seed": seed, "by": "episode"},
        "rebuilt_dictionary": {"mu": 0.05, "max_size": max_size},
        "rows": rows,
    }


def render(res: dict) -> str:
    m = res["machine"]
    a = res["agent"]
    lines = [
        "# Critic quality on a UR5 replay buffer (offline)",
        "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, "
        f"numpy {m['numpy']}; {m['date']}.",
        "",
        f"Checkpoint `{res['checkpoint']}`: {a['episodes']} episodes, {a['env_steps']} env steps, "
        f"{res['buffer_transitions']} transitions in the buffer; trained with sigma {a['sigma']:g}, "
        f"mu {a['mu']:g} ({a['atoms']} atoms), reward_scale {a['reward_scale']:g}, critic.data "
        f"{a['critic_data']}, alpha {a['alpha']:.3g}.",
        "",
        "Fit on 80 % of the episodes, scored on the held-out 20 % (whole episodes). "
        "Residual = ||M w - y|| / ||y|| on held-out rows (1 = the residual of w = 0; strict, "
        "see `klsac_core.diagnostics`). corr(Q, G): Pearson correlation of Q(s, a) with the "
        "held-out discounted return-to-go; corr(Q, r) with the reward. Q term / Q other: "
        "mean Q of terminal (collision) and other held-out transitions (reward units x "
        "reward_scale).",
        "",
        "| representation | critic | atoms | residual | corr(Q, G) | corr(Q, r) | Q term | Q other | abs(w) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['representation']} | {r['label']} | {r['atoms']} | {r['heldout_residual']:.3f} | "
            f"{r['corr_q_return']:.3f} | {r['corr_q_reward']:.3f} | {r['q_terminal']:.1f} | "
            f"{r['q_nonterminal']:.1f} | {r['weight_norm']:.3g} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="KLSAC agent checkpoint directory")
    p.add_argument("--sigmas", default="0.5,1.0,1.5", help="kernel widths of the rebuilt dictionaries")
    p.add_argument("--max-size", type=int, default=1000, help="atoms of the rebuilt dictionaries")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=RESULTS / "critic_quality")
    args = p.parse_args()
    torch.set_num_threads(1)
    res = run(args.checkpoint, [float(s) for s in args.sigmas.split(",")], args.max_size, args.seed)
    res["machine"] = machine()
    res["command"] = " ".join([".venv/bin/python benchmarks/critic_quality.py", *sys.argv[1:]])
    atomic_write(args.out.with_suffix(".json"), json.dumps(res, indent=1, allow_nan=True))
    atomic_write(args.out.with_suffix(".md"), render(res))
    print(args.out.with_suffix(".md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
