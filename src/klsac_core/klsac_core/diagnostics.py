"""Offline quality of the linear critic on a replay buffer (no environment needed).

The LS²BR critic is a projected fixed point (Eq. 19), so its training residual says little
about whether the features can represent the soft Q-function. These helpers measure it
the way one validates any regression: fit on some episodes of a replay buffer, evaluate on
held-out episodes, with

* the held-out relative soft Bellman residual ``||M w - y|| / ||y||`` (rows of Eqs. (17)-
  (18) for the *held-out* transitions; 0 = exact, 1 = the residual of ``w = 0``). ``y`` is
  about ``(1 - gamma)`` times the scale of ``Q``, so this is a strict measure: a fixed point
  (which does not minimise it) often scores near or above 1 even when it ranks well;
* the correlation of ``Q(s, a)`` with the discounted Monte-Carlo return-to-go of the
  held-out episodes and with the immediate reward (is the ranking of state-actions right?);
* the mean ``Q`` of terminal (e.g. collision) versus non-terminal transitions.

``q_action_gradient`` returns the gradient the actor follows, ``d min(Q1, Q2) / d a`` (the
Q-term of Eq. (21)), and ``row_cosines`` compares it with a task's known improvement
direction (``benchmarks/critic_gradient.py`` uses the UR5 Jacobian).

``critic_quality`` runs this for an agent's replay buffer with either the agent's own
dictionary and normaliser, or a rebuilt representation (other kernel width, bounds fitted
to the data, other dictionary size), so representation choices can be compared on the
same data without re-training. ``benchmarks/critic_quality.py`` is the command line.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch

from .critic import LS2BRAccumulator, fixed_point_terms, solve_ridge_system
from .kernel import ALDDictionary
from .normalization import BoxNormalizer

if TYPE_CHECKING:
    from .agent import KLSAC

__all__ = [
    "CriticQuality",
    "critic_quality",
    "episode_ids",
    "evaluate_weights",
    "heldout_mask",
    "lstd_weights",
    "q_action_gradient",
    "q_values",
    "ranking_agreement",
    "returns_to_go",
    "row_cosines",
]


def _ends(episode_ends: np.ndarray) -> np.ndarray:
    ends = np.asarray(episode_ends, dtype=bool).reshape(-1)
    return ends


def episode_ids(episode_ends: np.ndarray) -> np.ndarray:
    """Episode index of every transition, given ``episode_ends[i]`` (terminated or
    truncated at transition ``i``) in time order."""
    ends = _ends(episode_ends)
    if ends.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(ends[:-1])]).astype(np.int64)


def returns_to_go(rewards: np.ndarray, episode_ends: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return from each transition to the end of its episode (no bootstrap past
    an episode end; the last, unfinished episode is cut at the buffer's end)."""
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    ends = _ends(episode_ends)
    if r.shape != ends.shape:
        raise ValueError(f"rewards, episode_ends: shapes differ: {r.shape} vs {ends.shape}")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma: must lie in [0, 1], got {gamma!r}")
    out = np.empty_like(r)
    acc = 0.0
    for i in range(r.size - 1, -1, -1):
        if ends[i]:
            acc = 0.0
        acc = r[i] + gamma * acc
        out[i] = acc
    return out


def heldout_mask(episode_ends: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean mask of transitions whose *whole episode* is held out (each episode with
    probability ``fraction``), so no held-out state is a neighbour in time of a fitted one."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction: must lie in (0, 1), got {fraction!r}")
    ids = episode_ids(episode_ends)
    n_eps = int(ids.max()) + 1 if ids.size else 0
    return (rng.random(n_eps) < fraction)[ids]


def lstd_weights(phi: np.ndarray, m: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """``w* = (Phi^T M / N + lambda I)^-1 Phi^T y / N`` over all rows (Eq. (19))."""
    acc = LS2BRAccumulator(phi.shape[1])
    acc.add(phi, m, y)
    return acc.solve(ridge)[0]


@dataclass(frozen=True)
class CriticQuality:
    """Held-out quality of one critic (see the module docstring)."""

    label: str
    atoms: int
    heldout_residual: float
    corr_q_return: float
    corr_q_reward: float
    q_terminal: float
    q_nonterminal: float
    weight_norm: float

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or np.std(a) == 0.0 or np.std(b) == 0.0:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def evaluate_weights(label: str, w: np.ndarray, phi: np.ndarray, m: np.ndarray, y: np.ndarray,
                     returns: np.ndarray, rewards: np.ndarray, terminal: np.ndarray) -> CriticQuality:
    """Quality of ``Q = phi @ w`` on the given (held-out) rows."""
    q = phi @ w
    ny = float(np.linalg.norm(y))
    res = float(np.linalg.norm(m @ w - y)) / ny if ny > 0 else math.nan
    term = np.asarray(terminal, dtype=bool)
    return CriticQuality(
        label=label, atoms=int(phi.shape[1]), heldout_residual=res,
        corr_q_return=_corr(q, returns), corr_q_reward=_corr(q, rewards),
        q_terminal=float(q[term].mean()) if term.any() else math.nan,
        q_nonterminal=float(q[~term].mean()) if (~term).any() else math.nan,
        weight_norm=float(np.linalg.norm(w)),
    )


def critic_quality(
    agent: KLSAC,
    *,
    representation: Literal["agent", "rebuilt"] = "agent",
    obs_bounds: Literal["declared", "data"] = "declared",
    sigma: float | None = None,
    mu: float | None = None,
    max_size: int | None = None,
    ridges: tuple[float, ...] = (1e-4, 1e-3, 1e-2),
    batch_size: int | None = None,
    test_fraction: float = 0.2,
    seed: int = 0,
) -> list[CriticQuality]:
    """Fit LS²BR critics on the training episodes of ``agent.buffer``, score them on the
    held-out episodes (see the module docstring).

    Next actions ``a' ~ pi(.|s')`` and ``log pi`` come from the agent's actor (one sample
    per transition, drawn once with a generator seeded by ``seed``) and its temperature, so
    every representation is evaluated against the same soft Bellman targets.

    Args:
        agent: a (loaded) agent with a non-empty buffer and a built dictionary.
        representation: ``"agent"`` = its dictionary and normaliser (also scores the weights
            it was trained to, ``w_bar``); ``"rebuilt"`` = a new ALD dictionary over the
            training ``(s, a)`` with ``sigma``/``mu``/``max_size`` (default: the agent's)
            and states normalised by ``obs_bounds``.
        ridges: the lambda values to fit with, each on the whole training split.
        batch_size: also fit each ridge on one random batch of this size (the
            ``critic.data: batch`` solve), to show its variance.
        test_fraction: probability that an episode is held out.
        seed: held-out split, action samples and batch draws.

    Returns:
        One :class:`CriticQuality` per fitted critic (plus the agent's own weights).
    """
    buf = agent.buffer
    if len(buf) < 10 or not agent.warmed_up:
        raise ValueError("agent: needs a replay buffer of >= 10 transitions and a built dictionary")
    cfg = agent.config
    idx = buf.ordered_indices()
    obs, act, nxt = buf.obs[idx], buf.action[idx], buf.next_obs[idx]
    terminal = buf.terminated[idx].astype(bool)
    ends = terminal | buf.truncated[idx].astype(bool)
    rewards = cfg.critic.reward_scale * buf.reward[idx].astype(np.float64)
    gamma = cfg.critic.gamma
    rng = np.random.default_rng(seed)
    test = heldout_mask(ends, test_fraction, rng)
    if test.all() or not test.any():
        raise ValueError("test_fraction: the split left no training or no held-out episode")
    returns = returns_to_go(rewards, ends, gamma)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        a2, logp = agent.actor.sample(torch.as_tensor(agent._norm_obs(nxt), dtype=torch.float32), gen)
    a2_np = a2.numpy().astype(np.float64)
    logp_np = logp.numpy().astype(np.float64)

    if representation == "agent":
        def norm(x: np.ndarray) -> np.ndarray:
            return agent._norm_obs(x)
        dictionary = agent.dictionary
    else:
        if obs_bounds == "data":  # as agent.obs_bounds: data, fitted on the training split
            fitted = BoxNormalizer(agent.observation_space.low, agent.observation_space.high, "obs")
            fitted.fit(np.concatenate([obs[~test], nxt[~test]]), cfg.agent.obs_bound_margin,
                       replace_finite=True, min_span=cfg.agent.obs_min_span)
            norm = fitted.normalize
        else:
            def norm(x: np.ndarray) -> np.ndarray:
                return agent._norm_obs(x)
        dictionary = ALDDictionary(
            agent.obs_dim + agent.act_dim,
            cfg.kernel.sigma if sigma is None else sigma,
            cfg.kernel.mu if mu is None else mu,
            cfg.kernel.max_size if max_size is None else max_size,
            cfg.kernel.jitter,
        )
        dictionary.update(agent._c(norm(obs[~test]), np.clip(act[~test], -1, 1)))
    phi = dictionary.features(agent._c(norm(obs), np.clip(act, -1, 1)))
    phi_next = dictionary.features(agent._c(norm(nxt), a2_np))
    discount = gamma * (1.0 - terminal.astype(np.float64))
    m, y = fixed_point_terms(phi, phi_next, rewards, discount, logp_np, agent.alpha)
    tr, te = ~test, test

    def score(label: str, w: np.ndarray) -> CriticQuality:
        return evaluate_weights(label, w, phi[te], m[te], y[te], returns[te], rewards[te], terminal[te])

    out: list[CriticQuality] = []
    if representation == "agent" and agent.w_bar[0].size == len(dictionary):
        out.append(score("as trained (w_bar, twin 1)", agent.w_bar[0]))
    for ridge in ridges:
        out.append(score(f"whole split, ridge {ridge:g}", lstd_weights(phi[tr], m[tr], y[tr], ridge)))
        if batch_size is not None:
            rows = rng.choice(np.flatnonzero(tr), size=min(batch_size, int(tr.sum())), replace=False)
            w, _ = solve_ridge_system(phi[rows], m[rows], y[rows], ridge)
            out.append(score(f"one batch of {rows.size}, ridge {ridge:g}", w))
    return out


def _state_action_rows(agent: KLSAC, obs: np.ndarray, action: np.ndarray, doing: str) -> tuple[np.ndarray, np.ndarray]:
    """``(obs, action)`` as float64 ``(n, obs_dim)`` / ``(n, act_dim)`` arrays of a built critic.

    Raises:
        ValueError: no dictionary yet, or wrong shapes (the message names the argument).
    """
    if not agent.warmed_up:
        raise ValueError(f"dictionary: is empty; build it before {doing} the critic")
    o = np.asarray(obs, dtype=np.float64)
    a = np.asarray(action, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != agent.obs_dim:
        raise ValueError(f"obs: expected shape (n, {agent.obs_dim}), got {o.shape}")
    if a.shape != (o.shape[0], agent.act_dim):
        raise ValueError(f"action: expected shape ({o.shape[0]}, {agent.act_dim}), got {a.shape}")
    return o, a


def q_action_gradient(agent: KLSAC, obs: np.ndarray, action: np.ndarray,
                      which: Literal["online", "target"] = "target") -> np.ndarray:
    """``d min(Q1, Q2)(s, a) / d a`` for every row: the critic term of the actor gradient
    (Eq. (21), before the chain rule through the reparameterised action of Eq. (23)).

    Args:
        agent: a KLSAC agent with a built dictionary and solved critics.
        obs: ``(n, obs_dim)`` raw observations.
        action: ``(n, act_dim)`` actions in ``[-1, 1]``.
        which: ``"target"`` (``w_bar``) or ``"online"`` (``w``) critic weights.

    Returns:
        ``(n, act_dim)`` float64 gradients (in scaled-reward units per unit action).

    Raises:
        ValueError: no dictionary yet, or wrong shapes.
    """
    o, a = _state_action_rows(agent, obs, action, "differentiating")
    s = torch.as_tensor(agent._norm_obs(o), dtype=torch.float64)
    at = torch.as_tensor(np.clip(a, -1.0, 1.0), dtype=torch.float64).requires_grad_(True)
    phi = agent.dictionary.features_torch(agent.kernel_input_torch(s, at))
    src = agent.w if which == "online" else agent.w_bar
    w1, w2 = (torch.as_tensor(w, dtype=torch.float64) for w in src)
    torch.minimum(phi @ w1, phi @ w2).sum().backward()
    assert at.grad is not None
    return at.grad.numpy().copy()


def row_cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine of the angle between matching rows of ``a`` and ``b`` (NaN for a zero row)."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2:
        raise ValueError(f"a, b: expected two (n, k) arrays of one shape, got {x.shape} and {y.shape}")
    den = np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.sum(x * y, axis=1) / np.where(den > 0, den, 1.0), np.nan)


def q_values(agent: KLSAC, obs: np.ndarray, action: np.ndarray,
             which: Literal["online", "target"] = "target") -> np.ndarray:
    """``min(Q1, Q2)(s, a)`` (Eq. (11), twin minimum, scaled-reward units) for every row,
    in float64: the quantity the actor's Eq. (20) maximises.

    Raises:
        ValueError: no dictionary yet, or wrong shapes.
    """
    o, a = _state_action_rows(agent, obs, action, "evaluating")
    phi = agent.dictionary.features(agent._sa(o, a))
    src = agent.w if which == "online" else agent.w_bar
    return np.minimum(phi @ src[0], phi @ src[1])


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..k-1 along the last axis, ties broken by order (continuous data)."""
    return np.argsort(np.argsort(x, axis=-1, kind="stable"), axis=-1).astype(np.float64)


def ranking_agreement(q: np.ndarray, returns: np.ndarray) -> dict[str, float]:
    """How well a critic orders candidate actions at fixed states.

    Args:
        q: ``(n_states, k)`` critic values of ``k`` candidate actions per state.
        returns: ``(n_states, k)`` Monte-Carlo returns of the same (state, action) pairs.

    Returns:
        ``spearman``: mean over states of the rank correlation of ``q`` with ``returns``
        (1 = same order, 0 = unrelated, -1 = reversed); ``pairwise``: share of the pairs
        of candidates (with different returns) that ``q`` orders like ``returns``;
        ``top1``: share of states where the candidate with the largest ``q`` has the
        largest return (``1/k`` by chance); ``regret``: mean return lost by taking the
        ``q``-best candidate instead of the return-best one.

    Raises:
        ValueError: shapes differ, fewer than 2 candidates, or NaN/inf.
    """
    q = np.asarray(q, dtype=np.float64)
    g = np.asarray(returns, dtype=np.float64)
    if q.shape != g.shape or q.ndim != 2 or q.shape[1] < 2:
        raise ValueError(f"q, returns: expected two (n_states, k >= 2) arrays of one shape, got {q.shape}, {g.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(g))):
        raise ValueError("q, returns: contain NaN or inf")
    rq, rg = _ranks(q), _ranks(g)
    rq -= rq.mean(axis=1, keepdims=True)
    rg -= rg.mean(axis=1, keepdims=True)
    spearman = np.sum(rq * rg, axis=1) / np.sqrt(np.sum(rq * rq, axis=1) * np.sum(rg * rg, axis=1))
    dq = np.sign(q[:, :, None] - q[:, None, :])
    dg = np.sign(g[:, :, None] - g[:, None, :])
    valid = dg != 0
    pairwise = float(np.sum((dq == dg) & valid) / max(int(np.sum(valid)), 1))
    best_q = np.argmax(q, axis=1)
    rows = np.arange(q.shape[0])
    return {"spearman": float(np.mean(spearman)), "pairwise": pairwise,
            "top1": float(np.mean(g[rows, best_q] == g.max(axis=1))),
            "regret": float(np.mean(g.max(axis=1) - g[rows, best_q]))}
