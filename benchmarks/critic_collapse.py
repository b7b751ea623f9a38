"""What does a collapsing KLSAC critic believe? At the states where the deterministic policy
drives into the table, compare the critic with what happens (docs/learning.md, "What to
try next").

Run on the checkpoints of a run that collapses (``learning_success.py --save-dir``)::

    .venv/bin/python benchmarks/critic_collapse.py \\
        --checkpoint runs/s7/ckpt_progress_e3/seed0/episode500 [--checkpoint ...] \\
        --env-set reward_mode=progress --env-set e3_without_obstacles=true --env-set e3=50 \\
        [--layouts 40] --out benchmarks/results/critic_collapse

Per checkpoint, the policy runs deterministically on ``--layouts`` held-out layouts (reset
seeds ``COLLAPSE_SEED + j``, disjoint from training and from the other evaluations). At the
last state ``s`` of every episode that ends in a contact:

* ``Q(s, a_pi)`` of the action that made the contact, against the scaled reward it got.
  The transition is terminal, so a correct critic has ``Q = r``; ``Q - r`` is the
  over-estimate of the crash.
* ``Q(s, a_E)`` of the scripted expert's action from ``s`` (replanned from ``s``), against
  its Monte-Carlo value under the policy: the layout replayed to ``s``, then ``a_E``, then
  the policy (the ``Q^pi`` the critic estimates).
* How often the critic prefers the crash to the expert's action, and how often the returns
  do.
* The novelty ``1 - max phi^2`` of both actions, against its median on the replay buffer
  (is the crash out of the data?).

And on the replay buffer: the mean of ``Q - r`` on its terminal (contact) transitions.
A critic that fits terminal transitions has this near 0, so a large positive value says
the crash is not learnt at all.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import atomic_write, machine  # noqa: E402
from critic_ranking import _rollout  # noqa: E402
from learning_success import _env_config  # noqa: E402

COLLAPSE_SEED = 3_000_000


def _novelty(agent: Any, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """``actor.novelty_weight``'s term (``klsac_core.agent.novelty_residual``) of each row."""
    import torch

    from klsac_core.agent import novelty_residual

    phi = agent.dictionary.features(agent._sa(np.atleast_2d(obs), np.atleast_2d(action)))
    return novelty_residual(torch.as_tensor(phi)).numpy()


def _critic_stats(agent: Any, cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The critic's side of the comparison for ``agent`` (the checkpoint's or a re-solved one)."""
    from klsac_core.diagnostics import q_values

    scale = agent.config.critic.reward_scale
    buf = agent.buffer
    idx = buf.ordered_indices()
    term = idx[buf.terminated[idx]]
    sample = np.random.default_rng(0).choice(idx, size=min(2000, idx.size), replace=False)
    out: dict[str, Any] = {
        "atoms": len(agent.dictionary),
        "buffer": {
            "transitions": int(idx.size), "terminal": int(term.size),
            "terminal_mean_q_minus_r": float(np.mean(q_values(agent, buf.obs[term], buf.action[term])
                                                     - scale * buf.reward[term])) if term.size else float("nan"),
            "terminal_mean_r": float(np.mean(scale * buf.reward[term])) if term.size else float("nan"),
            "mean_q": float(np.mean(q_values(agent, buf.obs[sample], buf.action[sample]))),
            "median_novelty": float(np.median(_novelty(agent, buf.obs[sample], buf.action[sample]))),
        },
    }
    if cases:
        s = np.stack([c["s"] for c in cases])
        q_pi = q_values(agent, s, np.stack([c["a_pi"] for c in cases]))
        q_e = q_values(agent, s, np.stack([c["a_e"] for c in cases]))
        ret_pi = np.array([c["return_crash"] for c in cases])
        ret_e = np.array([c["return_expert"] for c in cases])
        out.update({
            "mean_q_crash": float(np.mean(q_pi)), "mean_return_crash": float(np.mean(ret_pi)),
            "mean_q_expert": float(np.mean(q_e)), "mean_return_expert": float(np.mean(ret_e)),
            "critic_prefers_crash": float(np.mean(q_pi > q_e)),
            "returns_prefer_crash": float(np.mean(ret_pi > ret_e)),
            "novelty_crash": float(np.median(_novelty(agent, s, np.stack([c["a_pi"] for c in cases])))),
            "novelty_expert": float(np.median(_novelty(agent, s, np.stack([c["a_e"] for c in cases])))),
        })
    return out


def measure(checkpoint: Path, env_sets: list[str], layouts: int, variants: list[str]) -> dict[str, Any]:
    import torch
    from critic_ranking import refit

    from klsac_core.agent import KLSAC
    from ur5_sim_bridge.envs import ScriptedExpert, UR5GraspEnv

    torch.set_num_threads(1)
    agent = KLSAC.load(checkpoint)
    gamma, scale = agent.config.critic.gamma, agent.config.critic.reward_scale
    cfg = _env_config(env_sets)
    env = UR5GraspEnv(config=cfg)
    expert = ScriptedExpert(cfg)
    cases: list[dict[str, Any]] = []
    for j in range(layouts):
        seed = COLLAPSE_SEED + j
        states, actions, _, _ = _rollout(env, agent, seed, [], None, gamma, scale)
        if not env.task_state().collision:
            continue
        t = len(actions) - 1
        s, a_pi = states[t], actions[t]
        # the crash: replay to s, execute a_pi (terminal): its scaled reward
        _, _, ret_pi, _ = _rollout(env, agent, seed, actions[:t], a_pi, gamma, scale)
        expert.reset()
        a_e = np.clip(agent.from_env_action(np.asarray(expert.act(s), dtype=np.float64)), -1.0, 1.0)
        _, _, ret_e, _ = _rollout(env, agent, seed, actions[:t], a_e, gamma, scale)
        cases.append({"s": s, "a_pi": a_pi, "a_e": a_e, "return_crash": ret_pi, "return_expert": ret_e, "step": t})
    env.close()
    out: dict[str, Any] = {"checkpoint": str(checkpoint), "layouts": layouts, "contact_episodes": len(cases),
                           **_critic_stats(agent, cases), "variants": {}}
    for spec in variants:
        alt = refit(agent, [x for x in spec.split(",") if x])
        out["variants"][spec or "re-solved (same config)"] = _critic_stats(alt, cases)
    return out


def render(res: dict[str, Any]) -> str:
    lines = [
        "# What a collapsing critic believes at the crash", "",
        f"Command: `{res['command']}`  ",
        f"Machine: {res['machine']}", "",
        "At the last state of every held-out episode the deterministic policy ends in a contact: "
        "Q of the crash action vs its (terminal) scaled reward, Q of the scripted expert's action "
        "from the same state vs its Monte-Carlo value under the policy; novelty = 1 - max phi^2 "
        "(buffer median for reference). Buffer: mean Q - r over its terminal transitions.", "",
        "| checkpoint | contact episodes | Q(crash) / its return | Q(expert) / its return | critic prefers crash | "
        "returns prefer crash | novelty crash / expert / buffer | buffer terminal Q - r (r) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [(m["checkpoint"], m, m) for m in res["checkpoints"]]
    rows += [(f"{m['checkpoint']} re-solved: {name}", m, v) for m in res["checkpoints"] for name, v in m["variants"].items()]
    for label, m, c in rows:
        b = c["buffer"]
        if m["contact_episodes"]:
            lines.append(
                f"| {label} | {m['contact_episodes']}/{m['layouts']} | "
                f"{c['mean_q_crash']:+.2f} / {c['mean_return_crash']:+.2f} | "
                f"{c['mean_q_expert']:+.2f} / {c['mean_return_expert']:+.2f} | {100 * c['critic_prefers_crash']:.0f} % | "
                f"{100 * c['returns_prefer_crash']:.0f} % | {c['novelty_crash']:.3f} / {c['novelty_expert']:.3f} / "
                f"{b['median_novelty']:.3f} | {b['terminal_mean_q_minus_r']:+.2f} ({b['terminal_mean_r']:+.2f}) |")
        else:
            lines.append(f"| {label} | 0/{m['layouts']} | | | | | - / - / {b['median_novelty']:.3f} | "
                         f"{b['terminal_mean_q_minus_r']:+.2f} ({b['terminal_mean_r']:+.2f}) |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", action="append", required=True, type=Path)
    ap.add_argument("--env-set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--layouts", type=int, default=40)
    ap.add_argument("--variant", action="append", default=[], metavar="SECTION.KEY=VALUE[,...]",
                    help="also re-solve the critic on the checkpoint's buffer with these overrides "
                    "('' = the same config), as benchmarks/critic_ranking.py does")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "critic_collapse"))
    args = ap.parse_args()
    res = {"command": " ".join([".venv/bin/python", "benchmarks/critic_collapse.py", *sys.argv[1:]]),
           "machine": machine(), "env_set": args.env_set,
           "checkpoints": [measure(c, args.env_set, args.layouts, args.variant) for c in args.checkpoint]}
    out = Path(args.out)
    atomic_write(out.with_suffix(".json"), json.dumps(res, indent=2))
    atomic_write(out.with_suffix(".md"), render(res))
    print(render(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
