"""Does the KLSAC critic rank actions correctly? ``Q(s, .)`` against Monte-Carlo returns of
perturbed policy actions, at states the policy visits (issue: "the critic ranks the actor's
actions above the expert's").

Writes ``OUT.json`` and ``OUT.md`` (default ``benchmarks/results/critic_ranking``).

Run::

    .venv/bin/python benchmarks/critic_ranking.py --checkpoint runs/abl/ck_bc10/seed0/episode250 \\
        [--checkpoint ...] [--layouts 20] [--obstacles] [--out benchmarks/results/critic_ranking]

For each checkpoint: the deterministic policy runs on ``--layouts`` held-out layouts (reset
seeds ``RANK_SEED + j``, disjoint from training and from ``learning_success``'s evaluation).
At steps ``STEPS`` (approach, grasp, transport) the candidates are the policy action and
``PER_SIGMA`` Gaussian perturbations of it for each std in ``SIGMAS`` (normalised action units,
clipped to [-1, 1]). Each candidate's return is measured by replaying the layout from reset
(the prefix actions again, checked to reproduce the recorded state), executing the
candidate, then following the deterministic policy to the episode's end: the discounted sum
(the critic's gamma) of scaled rewards, i.e. the Monte-Carlo value of ``Q^pi(s, a)`` without
the entropy bonus (equal for all candidates of a state up to the policy's log-probability).
Reported: mean Spearman rank correlation of ``min(Q1, Q2)(s, .)`` with the returns, share of
candidate pairs ordered correctly, top-1 agreement (chance: 1/k), regret of the Q-best
candidate, and the same for two reference rankers: the one-step reward of the candidate and
a random ranker.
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

from bench_io import machine, write_results  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
RANK_SEED = 2_000_000
STEPS = (1, 3, 5, 7, 9, 12)
SIGMAS = (0.05, 0.1, 0.2, 0.4)
PER_SIGMA = 2


def _rollout(env: Any, agent: Any, seed: int, prefix: list[np.ndarray], first: np.ndarray | None,
             gamma: float, scale: float) -> tuple[list[np.ndarray], list[np.ndarray], float, float]:
    """Reset with ``seed``, execute ``prefix``, then ``first`` (if given), then the
    deterministic policy. Returns the states and actions from the start, the discounted
    scaled return from the step after the prefix, and that step's scaled reward."""
    obs, _ = env.reset(seed=seed)
    states, actions = [obs], []
    done = False
    ret, disc, r0 = 0.0, 1.0, float("nan")
    t = 0
    while not done:
        if t < len(prefix):
            a = prefix[t]
        elif t == len(prefix) and first is not None:
            a = first
        else:
            a = agent.predict(obs, deterministic=True)
        obs, r, te, tr, _ = env.step(a)
        if t >= len(prefix):
            if t == len(prefix):
                r0 = scale * float(r)
            ret += disc * scale * float(r)
            disc *= gamma
        states.append(obs)
        actions.append(np.asarray(a, dtype=np.float64))
        done = te or tr
        t += 1
    return states, actions, ret, r0


def refit(agent: Any, sets: list[str]) -> Any:
    """A copy of ``agent`` with config overrides ``SECTION.KEY=VALUE``, the same replay
    buffer, actor, observation bounds and temperature, whose dictionary is rebuilt on the
    whole buffer (Algorithm 1) and whose twin critics are solved once on it (Eq. (19), the
    whole-buffer accumulation): a critic variant evaluating the *same* policy on the *same*
    data."""
    import torch
    import yaml

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict, config_to_dict

    d = config_to_dict(agent.config)
    for item in sets:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        d[section][name] = yaml.safe_load(value)
    d["critic"]["data"] = "buffer"
    new = KLSAC(agent.observation_space, agent.action_space, config_from_dict(d), seed=agent.seed)
    new.buffer.load_state_arrays(agent.buffer.state_arrays())
    new.actor.load_state_dict(agent.actor.state_dict())
    new.obs_normalizer = agent.obs_normalizer
    new._sync_predict_cache()
    with torch.no_grad():
        new.log_alpha.copy_(agent.log_alpha.detach())
    idx = new.buffer.ordered_indices()
    new.dictionary.update(new._sa(new.buffer.obs[idx], new.buffer.action[idx]))
    new._resize_weights()
    for i in range(2):
        w, _, _, _ = new._solve_critic(i)
        new.w[i], new.w_bar[i] = w, w.copy()
    return new


def collect(agent: Any, obstacles: bool, layouts: int, rng: np.random.Generator,
            ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray, np.ndarray, float]:
    """The candidate sets: at steps ``STEPS`` of the deterministic policy on ``layouts``
    held-out layouts, the policy action and its perturbations, each with its Monte-Carlo
    return (replayed from reset). Returns per state the repeated states ``(k, obs_dim)`` and
    candidates ``(k, act_dim)``, the returns and one-step rewards ``(n_states, k)``, each
    state's layout index, and the largest deviation of a replayed state from the recorded one."""
    from ur5_sim_bridge.envs import UR5GraspEnv

    gamma, scale = agent.config.critic.gamma, agent.config.critic.reward_scale
    env = UR5GraspEnv(obstacles=obstacles)
    gs, r1s, cand_s, cand_a, layout = [], [], [], [], []
    max_dev = 0.0
    for j in range(layouts):
        seed = RANK_SEED + j
        states, actions, _, _ = _rollout(env, agent, seed, [], None, gamma, scale)
        for t in STEPS:
            if t >= len(actions):
                continue
            s_t, a_t = states[t], actions[t]
            cands = [a_t] + [np.clip(a_t + sig * rng.standard_normal(a_t.shape), -1.0, 1.0)
                             for sig in SIGMAS for _ in range(PER_SIGMA)]
            g, r1 = [], []
            for c in cands:
                replay, _, ret, r0 = _rollout(env, agent, seed, actions[:t], c, gamma, scale)
                max_dev = max(max_dev, float(np.max(np.abs(replay[t] - s_t))))
                g.append(ret)
                r1.append(r0)
            cand_s.append(np.repeat(s_t[None], len(cands), axis=0))
            cand_a.append(np.stack(cands))
            gs.append(g)
            r1s.append(r1)
            layout.append(j)
    env.close()
    return cand_s, cand_a, np.array(gs), np.array(r1s), np.array(layout), max_dev


def measure(checkpoint: Path, layouts: int, obstacles: bool, rng: np.random.Generator,
            variants: list[str]) -> dict[str, Any]:
    import torch

    from klsac_core.agent import KLSAC
    from klsac_core.diagnostics import q_values, ranking_agreement

    torch.set_num_threads(1)
    agent = KLSAC.load(checkpoint)
    cand_s, cand_a, g, r1, _, max_dev = collect(agent, obstacles, layouts, rng)
    q = np.stack([q_values(agent, s_, a_) for s_, a_ in zip(cand_s, cand_a)])
    out = {"checkpoint": str(checkpoint), "states": int(q.shape[0]), "candidates": int(q.shape[1]),
           "replay_max_state_deviation": max_dev, "critic": ranking_agreement(q, g),
           "one_step_reward": ranking_agreement(r1, g),
           "random": ranking_agreement(rng.standard_normal(q.shape), g),
           "return_spread": float(np.mean(g.max(axis=1) - g.min(axis=1))),
           "policy_action_is_best": float(np.mean(np.argmax(g, axis=1) == 0)),
           "atoms": len(agent.dictionary), "variants": {}}
    for spec in variants:
        sets = [x for x in spec.split(",") if x]
        alt = refit(agent, sets)
        qv = np.stack([q_values(alt, s_, a_) for s_, a_ in zip(cand_s, cand_a)])
        out["variants"][spec or "refit (same config)"] = {
            **ranking_agreement(qv, g), "atoms": len(alt.dictionary),
            "spearman_vs_one_step_reward": ranking_agreement(qv, r1)["spearman"]}
    return out


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    lines = [
        "# Does the critic rank actions? `min(Q1, Q2)(s, .)` vs Monte-Carlo returns", "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, numpy {m['numpy']}; "
        f"{m['date']}.", "",
        f"States: the deterministic policy's steps {list(STEPS)} on {res['layouts']} held-out layouts (seeds "
        f"{RANK_SEED}..); candidates: the policy action + {PER_SIGMA} perturbations per std {list(SIGMAS)}. "
        "Return: discounted scaled reward from the candidate on, the policy afterwards (replayed from reset). "
        "Spearman: mean rank correlation per state; pairwise: candidate pairs ordered like the returns; top-1: "
        "Q-best candidate has the best return (chance 1/k); regret: return lost by the Q-best choice (scaled units). "
        "Reference rankers: the candidate's one-step reward, and random.", "",
        "| checkpoint | states x candidates | critic: Spearman / pairwise / top-1 / regret | one-step reward: "
        "Spearman / top-1 | random: Spearman / top-1 | return spread | policy action best |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res["runs"]:
        c, o, z = r["critic"], r["one_step_reward"], r["random"]
        lines.append(
            f"| `{r['checkpoint']}` | {r['states']} x {r['candidates']} | {c['spearman']:+.2f} / {c['pairwise']:.2f} / "
            f"{c['top1']:.2f} / {c['regret']:.2f} | {o['spearman']:+.2f} / {o['top1']:.2f} | "
            f"{z['spearman']:+.2f} / {z['top1']:.2f} | {r['return_spread']:.2f} | {r['policy_action_is_best']:.2f} |")
    if any(r["variants"] for r in res["runs"]):
        lines += ["", "Critic variants, each re-solved on the checkpoint's replay buffer for the checkpoint's actor "
                  "(dictionary rebuilt by Algorithm 1 on the whole buffer, one whole-buffer Eq. (19) solve):", "",
                  "| checkpoint | variant | atoms | Spearman | pairwise | top-1 | regret | Spearman vs one-step reward |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in res["runs"]:
            for name, v in r["variants"].items():
                lines.append(f"| `{r['checkpoint']}` | `{name}` | {v['atoms']} | {v['spearman']:+.2f} | "
                             f"{v['pairwise']:.2f} | {v['top1']:.2f} | {v['regret']:.2f} | "
                             f"{v['spearman_vs_one_step_reward']:+.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, type=Path)
    p.add_argument("--layouts", type=int, default=20)
    p.add_argument("--obstacles", action="store_true")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbations")
    p.add_argument("--variant", action="append", default=[], metavar="SECTION.KEY=VALUE[,...]",
                   help="also rank with a critic re-solved on the checkpoint's buffer with these overrides "
                        "('' = the checkpoint's own config, re-solved on the whole buffer); repeatable")
    p.add_argument("--out", type=Path, default=RESULTS / "critic_ranking")
    args = p.parse_args()
    for ck in args.checkpoint:
        if not ck.is_dir():
            p.error(f"--checkpoint: no such directory {ck}")
    rng = np.random.default_rng(args.seed)
    runs = []
    for ck in args.checkpoint:
        r = measure(ck, args.layouts, args.obstacles, rng, args.variant)
        print(json.dumps(r), flush=True)
        runs.append(r)
    res = {"runs": runs, "layouts": args.layouts, "machine": machine(),
           "command": " ".join([".venv/bin/python benchmarks/critic_ranking.py", *sys.argv[1:]])}
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
