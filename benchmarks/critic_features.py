"""Which linear feature class lets a least-squares critic rank actions? An offline probe
for the learning issue's crux ("the critic ranks the actor's actions above the expert's").

``benchmarks/critic_ranking.py`` measured the shipped Gaussian-kernel critic below chance and
the re-solved variants (narrower kernels, a wider action part, predicted-gripper inputs) at
+0.12..+0.42 Spearman, below the one-step reward's +0.50. This probe holds everything but
the feature class fixed and asks which class can represent and learn, from a checkpoint's
replay buffer, how ``Q^pi(s, .)`` orders candidate actions.

For each checkpoint: the candidate sets of ``critic_ranking.collect`` (the deterministic
policy's states on held-out layouts, its action and perturbations, Monte-Carlo returns of
each candidate followed by the deterministic policy; cached in ``--cache``). For each
feature class: LSTD-Q policy evaluation of that deterministic policy on the checkpoint's
critic rows (the demonstrations plus the window, ``KLSAC.critic_rows``), i.e. the Eq. (19)
fixed point ``w = (Phi^T (Phi - gamma (1 - d) Phi') + lambda I)^-1 Phi^T r`` with
``Phi' = phi(s', pi(s'))`` (no entropy term: the returns have none), and the candidates
ranked by ``phi(s, a)^T w``. Feature classes (``--features``, repeatable):

* ``gauss:SIGMA[:KAPPA]`` -- the paper's: a Gaussian kernel on ``concat(norm(s), KAPPA a)``
  over an ALD dictionary (Algorithm 1, Eqs. 1-7; ``kernel.mu``/``max_size`` of the
  checkpoint). ``gauss:4`` is the shipped critic re-solved this way.
* ``sxpoly:SIGMA:ORDER[:ATOMS]`` -- a product kernel ``k_s(s, s') p(a, a')``: a Gaussian on the
  normalised state over an ALD dictionary of *states*, times a polynomial in the action:
  ``phi(s, a) = k_s(s) (x) [1, a]`` (ORDER 1), ``... (x) [1, a, a*a]`` (ORDER 2, diagonal
  quadratic) or ``... (x) [1, a, a_i a_j (i <= j)]`` (ORDER 3: the full quadratic). Linear in
  the weights (Eq. (19) applies unchanged) and differentiable in ``a`` (Eq. (20) applies),
  with the action dependence explicit rather than limited by one Gaussian width (a
  kernelised relative of NAF's quadratic advantage, Gu et al. 2016). At most ATOMS
  (default 200) state atoms, so ``ATOMS x (1 + 6 [+ 6 | + 21])`` features.

* ``after:SIGMA[:SCALE[:ATOMS]]`` -- an afterstate kernel (Sutton & Barto, Section 6.8): a Gaussian
  on ``SCALE [g' - b, g' - y, b - y]``, where the commanded increment takes the gripper
  (``g'``, forward kinematics, ``ur5_sim_bridge.envs.task.predicted_gripper_offsets``)
  relative to the cube ``b`` and the target ``y`` (SCALE 20: 5 cm is one unit). The value
  of an action is the value of where it leads, so an action's effect learnt at one layout
  carries to the others. ATOMS: at most ``kernel.max_size`` of the checkpoint unless given.
* ``state_after:SIGMA[:SCALE[:ATOMS]]`` -- a Gaussian on ``concat(norm(s), SCALE [g' - b, g' - y])``.
* ``lookahead_critic`` -- the same lookahead with the checkpoint's own critic for the rest,
  ``reward_scale r^ + gamma min Q(s^', pi(s^'))``: what ``actor.lookahead`` has the actor ascend.
* ``lookahead:SIGMA`` -- not a Q-feature class but a one-step model lookahead: the Eq. (26)
  reward at the afterstate the kinematics predict plus ``gamma V(s^')``, ``V`` an LSTD(0)
  state value on Gaussian state features (:func:`lookahead_ranker`).

Reference rankers: the one-step reward and random (as in ``critic_ranking``).

Run::

    .venv/bin/python benchmarks/critic_features.py --checkpoint runs/q/ck_std01/seed0/episode250 \\
        --features gauss:4 --features sxpoly:1:2 [--layouts 10] [--cache runs/rank] [--out ...]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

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

from bench_io import machine, write_results  # noqa: E402
from critic_ranking import PER_SIGMA, RANK_SEED, SIGMAS, STEPS, collect  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "ablations"


def poly_action(a: np.ndarray, order: int) -> np.ndarray:
    """``[1, a]`` (order 1), ``[1, a, a*a]`` (2) or ``[1, a, a_i a_j for i <= j]`` (3)."""
    one = np.ones((a.shape[0], 1))
    if order == 1:
        return np.concatenate([one, a], axis=1)
    if order == 2:
        return np.concatenate([one, a, a * a], axis=1)
    iu = np.triu_indices(a.shape[1])
    return np.concatenate([one, a, (a[:, :, None] * a[:, None, :])[:, iu[0], iu[1]]], axis=1)


class FeatureClass:
    """``phi(s_norm, a)`` of one class, its dictionary built by ALD on the critic rows."""

    def __init__(self, spec: str, agent: Any) -> None:
        from klsac_core.kernel import ALDDictionary

        kind, *args = spec.split(":")
        if kind not in ("gauss", "sxpoly", "after", "state_after"):
            raise ValueError(f"--features: unknown class {kind!r} in {spec!r} (gauss, sxpoly, after, state_after)")
        self.spec, self.kind = spec, kind
        sigma = float(args[0])
        self.kappa = float(args[1]) if kind == "gauss" and len(args) > 1 else 1.0
        self.order = int(args[1]) if kind == "sxpoly" else 0
        self.scale = float(args[1]) if kind in ("after", "state_after") and len(args) > 1 else 20.0
        self.agent = agent
        if kind == "sxpoly" and self.order not in (1, 2, 3):
            raise ValueError(f"--features: ORDER must be 1, 2 or 3 in {spec!r}")
        k = agent.config.kernel
        dim = {"gauss": agent.obs_dim + agent.act_dim, "sxpoly": agent.obs_dim, "after": 9,
               "state_after": agent.obs_dim + 6}[kind]
        atoms = int(args[2]) if kind != "gauss" and len(args) > 2 else (200 if kind == "sxpoly" else k.max_size)
        self.dictionary = ALDDictionary(dim, sigma, k.mu, atoms, k.jitter)

    def _offsets(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``[g' - b, g' - y, b - y]`` [m] after the action (``g'``: forward kinematics of
        the commanded joint target; the cube ``b`` where it is now)."""
        import torch

        from ur5_sim_bridge.envs.task import predicted_gripper_offsets

        raw = self.agent.obs_normalizer.denormalize(s)
        with torch.no_grad():
            off = predicted_gripper_offsets(torch.as_tensor(raw), torch.as_tensor(a)).numpy()
        return np.concatenate([off, raw[:, 9:12] - raw[:, 12:15]], axis=1)

    def _c(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        if self.kind == "gauss":
            return np.concatenate([s, self.kappa * a], axis=1)
        if self.kind == "after":
            return self.scale * self._offsets(s, a)
        if self.kind == "state_after":
            return np.concatenate([s, self.scale * self._offsets(s, a)[:, :6]], axis=1)
        return s

    def build(self, s: np.ndarray, a: np.ndarray) -> None:
        self.dictionary.update(self._c(s, a))

    def __call__(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        phi = self.dictionary.features(self._c(s, a))
        if self.kind != "sxpoly":
            return phi
        p = poly_action(a, self.order)
        return (phi[:, :, None] * p[:, None, :]).reshape(phi.shape[0], -1)

    @property
    def size(self) -> int:
        n = len(self.dictionary)
        return n if self.kind != "sxpoly" else n * poly_action(np.zeros((1, 6)), self.order).shape[1]


def lstd_q(agent: Any, feats: FeatureClass, ridge: float, chunk: int = 2048) -> np.ndarray:
    """Eq. (19) policy evaluation of the deterministic policy on the critic rows."""
    from klsac_core.critic import LS2BRAccumulator, fixed_point_terms

    cfg = agent.config.critic
    idx = agent.critic_rows()
    b = agent.buffer.get(idx)
    s, s2 = agent._norm_obs(b.obs), agent._norm_obs(b.next_obs)
    a = np.clip(b.action, -1.0, 1.0)
    a2 = np.asarray(agent.predict(b.next_obs, deterministic=True), dtype=np.float64)
    feats.build(s, a)
    acc = LS2BRAccumulator(feats.size)
    for k in range(0, idx.size, chunk):
        sl = slice(k, k + chunk)
        phi, phi2 = feats(s[sl], a[sl]), feats(s2[sl], a2[sl])
        disc = cfg.gamma * (1.0 - b.terminated[sl].astype(np.float64))
        m, y = fixed_point_terms(phi, phi2, cfg.reward_scale * b.reward[sl], disc, np.zeros(phi.shape[0]), 0.0)
        acc.add(phi, m, y)
    w, _ = acc.solve(ridge)
    return w


def supervised_cv(phi: np.ndarray, g: np.ndarray, per_layout: np.ndarray, ridge: float, folds: int = 5) -> np.ndarray:
    """Ridge regression of the Monte-Carlo returns on the features, predicted for each
    state by a fit on the other layouts' candidates (``folds`` folds by layout, at least two
    layouts): what the class can represent of the action ranking when the targets are
    given, not learned."""
    n, k = g.shape
    q = np.zeros_like(g)
    layouts = np.unique(per_layout)
    for f in range(folds):
        held = np.isin(per_layout, layouts[f::folds])
        x = phi.reshape(n, k, -1)[~held].reshape(-1, phi.shape[1])
        y = g[~held].reshape(-1)
        w = np.linalg.solve(x.T @ x + ridge * x.shape[0] * np.eye(x.shape[1]), x.T @ y)
        q[held] = (phi.reshape(n, k, -1)[held] @ w)
    return q


def supervised_advantage_cv(phi: np.ndarray, g: np.ndarray, per_layout: np.ndarray, ridge: float,
                            folds: int = 5) -> np.ndarray:
    """:func:`supervised_cv` with the state's share removed: the features and the returns
    centred over each state's candidates (an advantage fit), so that only how the return
    varies with the action at a fixed state is asked of the class."""
    n, k = g.shape
    p3 = phi.reshape(n, k, -1)
    return supervised_cv((p3 - p3.mean(axis=1, keepdims=True)).reshape(n * k, -1),
                         g - g.mean(axis=1, keepdims=True), per_layout, ridge, folds)


def predicted_reward(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The Eq. (26) reward at the afterstate the kinematics predict
    (``ur5_sim_bridge.envs.task.lookahead_model``: the gripper at the forward kinematics of
    the commanded joint target, the cube where it is or carried with the gripper, no contact
    term): a model ranker that knows the reward and the arm, not the simulator's contacts."""
    return _model(obs, action)[1]


def predicted_next_obs(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The afterstate of :func:`predicted_reward`: ``[theta + a dq, g', b', y, ...]``."""
    return _model(obs, action)[0]


def _model(obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import torch

    from ur5_sim_bridge.envs.task import lookahead_model

    with torch.no_grad():
        nxt, r = lookahead_model(torch.as_tensor(obs, dtype=torch.float64), torch.as_tensor(action, dtype=torch.float64))
    return nxt.numpy(), r.numpy()


def lookahead_ranker(agent: Any, sigma: float, flat_s: np.ndarray, flat_a: np.ndarray, ridge: float,
                     ) -> tuple[np.ndarray, int]:
    """``reward_scale r^(s, a) + gamma V(s^')``: the predicted reward plus the discounted
    value of the predicted afterstate, ``V`` linear in Gaussian kernel features of the
    normalised state (an ALD dictionary of states), fitted by LSTD(0) (Eq. (19) with state
    features) on the checkpoint's critic rows (the behaviour's value)."""
    from klsac_core.critic import LS2BRAccumulator, fixed_point_terms
    from klsac_core.kernel import ALDDictionary

    cfg, k = agent.config.critic, agent.config.kernel
    idx = agent.critic_rows()
    b = agent.buffer.get(idx)
    s, s2 = agent._norm_obs(b.obs), agent._norm_obs(b.next_obs)
    d = ALDDictionary(agent.obs_dim, sigma, k.mu, k.max_size, k.jitter)
    d.update(s)
    acc = LS2BRAccumulator(len(d))
    for c in range(0, idx.size, 2048):
        sl = slice(c, c + 2048)
        phi, phi2 = d.features(s[sl]), d.features(s2[sl])
        disc = cfg.gamma * (1.0 - b.terminated[sl].astype(np.float64))
        m, y = fixed_point_terms(phi, phi2, cfg.reward_scale * b.reward[sl], disc, np.zeros(phi.shape[0]), 0.0)
        acc.add(phi, m, y)
    w, _ = acc.solve(ridge)
    nxt = agent._norm_obs(predicted_next_obs(flat_s, flat_a))
    return cfg.reward_scale * predicted_reward(flat_s, flat_a) + cfg.gamma * (d.features(nxt) @ w), len(d)


def lookahead_with_critic(agent: Any, flat_s: np.ndarray, flat_a: np.ndarray) -> np.ndarray:
    """What ``actor.lookahead`` has the actor ascend, with the checkpoint's own critic:
    ``reward_scale r^(s, a) + gamma min Q(s^', pi(s^'))`` (``KLSAC._lookahead_q``)."""
    from klsac_core.diagnostics import q_values

    cfg = agent.config.critic
    nxt = predicted_next_obs(flat_s, flat_a)
    a2 = np.asarray(agent.predict(nxt, deterministic=True), dtype=np.float64)
    return cfg.reward_scale * predicted_reward(flat_s, flat_a) + cfg.gamma * q_values(agent, nxt, a2)


def measure(checkpoint: Path, layouts: int, obstacles: bool, seed: int, specs: list[str], ridge: float,
            cache: Path | None) -> dict[str, Any]:
    import torch

    from klsac_core.agent import KLSAC
    from klsac_core.diagnostics import q_values, ranking_agreement

    torch.set_num_threads(1)
    agent = KLSAC.load(checkpoint)
    rng = np.random.default_rng(seed)
    path = None if cache is None else cache / f"{str(checkpoint).strip('/').replace('/', '_')}_L{layouts}_s{seed}_v2.npz"
    if path is not None and path.exists():
        z = np.load(path)
        cs, ca, g, r1, layout_of = z["states"], z["actions"], z["returns"], z["one_step"], z["layout"]
        rng = np.random.default_rng([seed, 1])
    else:
        cand_s, cand_a, g, r1, layout_of, _ = collect(agent, obstacles, layouts, rng)
        cs, ca = np.stack(cand_s), np.stack(cand_a)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, states=cs, actions=ca, returns=g, one_step=r1, layout=layout_of)
        rng = np.random.default_rng([seed, 1])
    n, k = g.shape
    flat_s, flat_a = cs.reshape(n * k, -1), ca.reshape(n * k, -1)
    out: dict[str, Any] = {
        "checkpoint": str(checkpoint), "states": n, "candidates": k, "rows": int(agent.critic_rows().size),
        "shipped_critic": ranking_agreement(q_values(agent, flat_s, flat_a).reshape(n, k), g),
        "one_step_reward": ranking_agreement(r1, g),
        "predicted_reward": ranking_agreement(predicted_reward(flat_s, flat_a).reshape(n, k), g),
        "random": ranking_agreement(rng.standard_normal(g.shape), g),
        "return_spread": float(np.mean(g.max(axis=1) - g.min(axis=1))),
        "policy_action_regret": float(np.mean(g.max(axis=1) - g[:, 0])),
        "policy_action_is_best": float(np.mean(np.argmax(g, axis=1) == 0)), "features": {}}
    for spec in specs:
        t0 = time.perf_counter()
        if spec.startswith("lookahead"):
            if spec == "lookahead_critic":
                q, atoms = lookahead_with_critic(agent, flat_s, flat_a), len(agent.dictionary)
            else:
                q, atoms = lookahead_ranker(agent, float(spec.split(":")[1]), flat_s, flat_a, ridge)
            q = q.reshape(n, k)
            nan = {"spearman": float("nan"), "top1": float("nan")}
            out["features"][spec] = {**ranking_agreement(q, g), "atoms": atoms, "features": atoms,
                                     "supervised_cv": nan, "supervised_advantage_cv": nan,
                                     "spearman_vs_one_step_reward": ranking_agreement(q, r1)["spearman"],
                                     "seconds": time.perf_counter() - t0}
            print(spec, json.dumps(out["features"][spec]), flush=True)
            continue
        feats = FeatureClass(spec, agent)
        w = lstd_q(agent, feats, ridge)
        q = (feats(agent._norm_obs(flat_s), np.clip(flat_a, -1, 1)) @ w).reshape(n, k)
        phi_c = feats(agent._norm_obs(flat_s), np.clip(flat_a, -1, 1))
        nan = {"spearman": float("nan"), "top1": float("nan")}
        cv = np.unique(layout_of).size >= 2  # a fit on other layouts needs two of them
        sup = ranking_agreement(supervised_cv(phi_c, g, layout_of, 1e-6), g) if cv else nan
        out["features"][spec] = {**ranking_agreement(q, g), "atoms": len(feats.dictionary), "features": feats.size,
                                 "supervised_cv": sup,
                                 "supervised_advantage_cv": ranking_agreement(
                                     supervised_advantage_cv(phi_c, g, layout_of, 1e-6), g) if cv else nan,
                                 "spearman_vs_one_step_reward": ranking_agreement(q, r1)["spearman"],
                                 "seconds": time.perf_counter() - t0}
        print(spec, json.dumps(out["features"][spec]), flush=True)
    return out


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    lines = [
        "# Which feature class lets the least-squares critic rank actions?", "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, numpy {m['numpy']}; "
        f"{m['date']}.", "",
        f"States: the deterministic policy's steps {list(STEPS)} on {res['layouts']} held-out layouts (seeds "
        f"{RANK_SEED}..); candidates: its action + {PER_SIGMA} perturbations per std {list(SIGMAS)}; return: the "
        "Monte-Carlo discounted scaled return (`critic_ranking.collect`). Each feature class: Eq. (19) LSTD-Q "
        f"evaluation of the deterministic policy on the checkpoint's critic rows (ridge {res['ridge']}). "
        "Spearman: mean per-state rank correlation with the returns; pairwise: pairs ordered right; top-1: the "
        "best-valued candidate is the best (chance 1/k); regret: return lost by the best-valued choice (a ranker "
        "whose regret is below the policy's own action's improves the policy one step). Last columns: "
        "the same features ridge-fitted to the Monte-Carlo returns themselves (5 folds by layout), scored on the "
        "held-out layouts: what the class can represent when the targets are given rather than learned; and the "
        "same fit with features and returns centred over each state's candidates (the advantage alone).", "",
        "| checkpoint | ranker | atoms / features | Spearman | pairwise | top-1 | regret | Spearman vs one-step reward "
        "| fit to the returns, held-out layouts: Spearman / top-1 | fit to the advantages: Spearman / top-1 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["runs"]:
        ck = f"`{r['checkpoint']}`"
        lines.append(f"| {ck} | the policy's own action (no ranking) | | | | {r['policy_action_is_best']:.2f} | "
                     f"{r['policy_action_regret']:.2f} | | | |")
        for name, v in (("shipped critic (checkpoint weights)", r["shipped_critic"]),
                        ("one-step reward (simulated)", r["one_step_reward"]),
                        ("one-step reward predicted (kinematics + Eq. (26))", r["predicted_reward"]),
                        ("random", r["random"])):
            lines.append(f"| {ck} | {name} | | {v['spearman']:+.2f} | {v['pairwise']:.2f} | {v['top1']:.2f} | "
                         f"{v['regret']:.2f} | | | |")
        for name, v in r["features"].items():
            sup = [f"{x['spearman']:+.2f} / {x['top1']:.2f}" if np.isfinite(x["spearman"]) else "-"
                   for x in (v["supervised_cv"], v["supervised_advantage_cv"])]
            lines.append(f"| {ck} | `{name}` | {v['atoms']} / {v['features']} | {v['spearman']:+.2f} | "
                         f"{v['pairwise']:.2f} | {v['top1']:.2f} | {v['regret']:.2f} | "
                         f"{v['spearman_vs_one_step_reward']:+.2f} | {sup[0]} | {sup[1]} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, type=Path)
    p.add_argument("--features", action="append", required=True, metavar="CLASS:ARGS")
    p.add_argument("--layouts", type=int, default=10)
    p.add_argument("--obstacles", action="store_true")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbations")
    p.add_argument("--ridge", type=float, default=1e-3)
    p.add_argument("--cache", type=Path, default=None, help="directory for the candidate sets (npz)")
    p.add_argument("--out", type=Path, default=RESULTS / "critic_features")
    args = p.parse_args()
    for ck in args.checkpoint:
        if not ck.is_dir():
            p.error(f"--checkpoint: no such directory {ck}")
    if args.layouts < 1:
        p.error("--layouts: must be >= 1")
    runs = [measure(ck, args.layouts, args.obstacles, args.seed, args.features, args.ridge, args.cache)
            for ck in args.checkpoint]
    res = {"runs": runs, "layouts": args.layouts, "ridge": args.ridge, "machine": machine(),
           "command": " ".join([".venv/bin/python benchmarks/critic_features.py", *sys.argv[1:]])}
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
