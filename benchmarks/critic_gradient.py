"""Does the KLSAC critic's action gradient point the actor toward the cube?

Writes ``benchmarks/results/critic_gradient.json`` and ``critic_gradient.md``.

Run::

    .venv/bin/python benchmarks/critic_gradient.py

The actor of Algorithm 2 improves only along ``d min(Q1, Q2) / d a`` (the Q-term of
Eq. (21)). On ``klsac/UR5Grasp-v0`` the first thing a policy must learn is to bring the
gripper to the cube; the joint-space direction that shrinks ``d(b, g)`` fastest is
``J_p(theta)^T (b - g)`` (``J_p``: the TCP's linear Jacobian; an action ``a`` moves the
joints by ``max_joint_step * a``). This script collects uniform-random episodes (what the
agent sees in its first few hundred episodes), fits the LS²BR critic on 250 of them by the
whole-buffer least-squares fixed point (Eq. (19), ``critic.data: buffer``) for several
settings, and reports on the 50 held-out episodes the cosine between the critic's action
gradient (at actions drawn from the initial actor) and that direction: +1 = straight to the
cube, 0 = no information, -1 = straight away.

Settings varied (the data are collected once, with the env's default e3 = 1000; other e3
values are applied by relabelling the reward of collision steps, which is exact because
Eq. (27) subtracts e3 once on those steps):

* the configuration (``config/klsac_paper.yaml``: Table 2; the ``KLSACConfig`` defaults the
  comparison ran; ``config/klsac_nodemo.yaml``: the approach recipe, config/klsac.yaml
  before demonstrations), and the recipe with one
  setting changed: the discount ``gamma`` (0 = the critic fits the one-step reward), the
  reward scale (at 1e-3 the entropy bonus outweighs the reward in the soft Bellman target),
  narrow kernels, the declared state bounds;
* ``e3`` on table contacts (1000 = ``e3_without_obstacles: true``, this package's default
  before 2026-12-13; 0 = Eq. (26) of the paper, no collision term without obstacles, the
  default now);
* the 20-step time limit bootstrapped (``truncated``, the correct treatment and the
  default) or treated as terminal.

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
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import machine, write_results  # noqa: E402

from klsac_core.agent import KLSAC  # noqa: E402
from klsac_core.config import KLSACConfig, config_from_dict, config_to_dict, load_config  # noqa: E402
from klsac_core.diagnostics import q_action_gradient, row_cosines  # noqa: E402
from ur5_sim_bridge.envs import EnvConfig, UR5GraspEnv  # noqa: E402
from ur5_sim_bridge.envs.kinematics import jacobian_tcp  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"

#: (label, base config: a YAML under config/ or "defaults", overrides, e3, truncation)
R = "klsac_nodemo.yaml"
VARIANTS: list[tuple[str, str, dict[str, dict[str, Any]], float, str]] = [
    ("config/klsac_paper.yaml", "klsac_paper.yaml", {}, 1000.0, "bootstrap"),
    ("config/klsac_paper.yaml", "klsac_paper.yaml", {}, 0.0, "bootstrap"),
    ("KLSACConfig defaults (the comparison)", "defaults", {}, 1000.0, "bootstrap"),
    ("config/klsac_nodemo.yaml (the approach recipe)", R, {}, 1000.0, "bootstrap"),
    ("config/klsac_nodemo.yaml (the approach recipe)", R, {}, 0.0, "bootstrap"),
    ("recipe, gamma 0.99", R, {"critic": {"gamma": 0.99}}, 0.0, "bootstrap"),
    ("recipe, gamma 0.99", R, {"critic": {"gamma": 0.99}}, 1000.0, "bootstrap"),
    ("recipe, gamma 0.99", R, {"critic": {"gamma": 0.99}}, 0.0, "terminal"),
    ("recipe, gamma 0.5", R, {"critic": {"gamma": 0.5}}, 0.0, "bootstrap"),
    ("recipe, gamma 0", R, {"critic": {"gamma": 0.0}}, 0.0, "bootstrap"),
    ("recipe, gamma 0", R, {"critic": {"gamma": 0.0}}, 1000.0, "bootstrap"),
    ("recipe, reward_scale 1e-3", R, {"critic": {"reward_scale": 1e-3}}, 0.0, "bootstrap"),
    ("recipe, sigma 1, mu 0.1", R, {"kernel": {"sigma": 1.0, "mu": 0.1}}, 0.0, "bootstrap"),
    ("recipe, declared bounds", R, {"agent": {"obs_bounds": "declared"}}, 0.0, "bootstrap"),
]


def collect(episodes: int, seed: int) -> dict[str, np.ndarray]:
    """Uniform-random episodes on the grasp env with e3 on table contacts (reset seeds
    ``seed + i``); ``fit_and_score`` relabels e3."""
    env = UR5GraspEnv(EnvConfig(e3_without_obstacles=True))
    rng = np.random.default_rng(seed)
    cols: dict[str, list[Any]] = {k: [] for k in ("obs", "action", "reward", "next_obs", "terminated",
                                                  "truncated", "collision", "episode")}
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        while True:
            a = rng.uniform(-1.0, 1.0, env.action_space.shape[0])
            nxt, r, term, trunc, info = env.step(a)
            for k, v in (("obs", obs), ("action", a), ("reward", r), ("next_obs", nxt), ("terminated", term),
                         ("truncated", trunc), ("collision", bool(info["collision"])), ("episode", ep)):
                cols[k].append(v)
            obs = nxt
            if term or trunc:
                break
    env.close()
    return {k: np.asarray(v) for k, v in cols.items()}


def _config(base: str, over: dict[str, dict[str, Any]]) -> KLSACConfig:
    d = config_to_dict(KLSACConfig() if base == "defaults" else load_config(ROOT / "config" / base))
    for sec, kv in over.items():
        d[sec].update(kv)
    d["critic"]["data"] = "buffer"
    d["agent"]["warmup_steps"] = d["buffer"]["capacity"]  # no scheduled updates while filling
    return config_from_dict(d)


def fit_and_score(data: dict[str, np.ndarray], train_eps: int, base: str, over: dict[str, dict[str, Any]],
                  e3: float, truncation: str, seed: int) -> dict[str, Any]:
    env = UR5GraspEnv(EnvConfig())
    agent = KLSAC(env.observation_space, env.action_space, _config(base, over), seed=seed)
    env.close()
    reward = data["reward"] + (EnvConfig().e3 - e3) * data["collision"]
    term = data["terminated"] | (data["truncated"] if truncation == "terminal" else False)
    trunc = data["truncated"] & ~term
    train = np.flatnonzero(data["episode"] < train_eps)
    for i in train:
        agent.observe(data["obs"][i], data["action"][i], float(reward[i]), data["next_obs"][i],
                      bool(term[i]), bool(trunc[i]))
    agent.build_dictionary()
    agent.update()  # critic.data: buffer -> Eq. (19) over every stored transition, both twins
    test = np.flatnonzero(data["episode"] >= train_eps)
    obs = data["obs"][test]
    with torch.no_grad():
        s = torch.as_tensor(agent._norm_obs(obs), dtype=torch.float32)
        act, _ = agent.actor.sample(s, torch.Generator().manual_seed(seed + 1))
    grad = q_action_gradient(agent, obs, act.numpy().astype(np.float64))
    toward = np.stack([jacobian_tcp(o[:6])[:3].T @ (o[9:12] - o[6:9]) for o in obs])
    cos = row_cosines(grad, toward)
    cos = cos[np.isfinite(cos)]
    cfg = agent.config
    return {
        "atoms": len(agent.dictionary), "sigma": cfg.kernel.sigma, "mu": cfg.kernel.mu,
        "gamma": cfg.critic.gamma, "obs_bounds": cfg.agent.obs_bounds, "reward_scale": cfg.critic.reward_scale,
        "e3": e3, "truncation": truncation, "heldout_states": int(cos.size),
        "cos_mean": float(cos.mean()), "cos_median": float(np.median(cos)), "frac_positive": float(np.mean(cos > 0)),
        "grad_norm_median": float(np.median(np.linalg.norm(grad, axis=1))),
    }


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    d = res["data"]
    lines = [
        "# Critic action gradient vs the direction to the cube (klsac/UR5Grasp-v0, offline)",
        "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, "
        f"numpy {m['numpy']}; {m['date']}.",
        "",
        f"Data: {d['episodes']} uniform-random episodes ({d['transitions']} transitions, {d['collisions']} "
        f"table collisions), reset seeds {d['seed']}..{d['seed'] + d['episodes'] - 1}; critic fit on the first "
        f"{d['train_episodes']} (whole-buffer Eq. (19), both twins), scored on the other "
        f"{d['episodes'] - d['train_episodes']} at actions drawn from the initial actor.",
        "",
        "cos = cosine between d min(Q1,Q2)/da and J_p(theta)^T (b - g), the joint-space direction "
        "that brings the gripper to the cube fastest: +1 straight toward, 0 no information, "
        "-1 straight away. An actor following the critic learns to approach only if cos > 0 "
        "on most states.",
        "",
        "| critic | obs bounds | sigma | mu | atoms | gamma | e3 | time limit | cos mean | cos median | share cos > 0 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['label']} | {r['obs_bounds']} | {r['sigma']:g} | {r['mu']:g} | {r['atoms']} | {r['gamma']:g} | "
            f"{r['e3']:g} | {r['truncation']} | {r['cos_mean']:+.3f} | {r['cos_median']:+.3f} | "
            f"{r['frac_positive']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--train-episodes", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variants", default="", metavar="I,J,...",
                   help=f"indices into VARIANTS (0..{len(VARIANTS) - 1}) to run (default: all)")
    p.add_argument("--out", type=Path, default=RESULTS / "critic_gradient")
    args = p.parse_args()
    if not 0 < args.train_episodes < args.episodes:
        p.error("--train-episodes: must lie strictly between 0 and --episodes")
    try:
        chosen = [int(x) for x in args.variants.split(",")] if args.variants else list(range(len(VARIANTS)))
    except ValueError:
        p.error(f"--variants: expected comma-separated integers, got {args.variants!r}")
    if any(not 0 <= i < len(VARIANTS) for i in chosen):
        p.error(f"--variants: indices must lie in 0..{len(VARIANTS) - 1}, got {args.variants!r}")
    torch.set_num_threads(1)
    data = collect(args.episodes, args.seed)
    rows = []
    for label, base, over, e3, trunc in (VARIANTS[i] for i in chosen):
        row = {"label": label, **fit_and_score(data, args.train_episodes, base, over, e3, trunc, args.seed)}
        print(json.dumps(row), flush=True)
        rows.append(row)
    res = {
        "data": {"episodes": args.episodes, "train_episodes": args.train_episodes, "seed": args.seed,
                 "transitions": int(data["reward"].size), "collisions": int(data["collision"].sum())},
        "rows": rows, "machine": machine(),
        "command": " ".join([".venv/bin/python benchmarks/critic_gradient.py", *sys.argv[1:]]),
    }
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
