"""Offline critic diagnostics against hand computations and a closed-form MDP."""

from __future__ import annotations

import numpy as np
import pytest

from klsac_core.diagnostics import (
    episode_ids,
    evaluate_weights,
    heldout_mask,
    lstd_weights,
    returns_to_go,
)


def test_returns_to_go_hand_example() -> None:
    # episodes: [1, 2, 3] (ends at index 2), [10, 20] (ends at 4), [5] (unfinished)
    r = np.array([1.0, 2.0, 3.0, 10.0, 20.0, 5.0])
    ends = np.array([0, 0, 1, 0, 1, 0], dtype=bool)
    g = 0.5
    expected = [1 + g * 2 + g * g * 3, 2 + g * 3, 3, 10 + g * 20, 20, 5]
    np.testing.assert_allclose(returns_to_go(r, ends, g), expected)
    np.testing.assert_array_equal(episode_ids(ends), [0, 0, 0, 1, 1, 2])
    with pytest.raises(ValueError, match="gamma"):
        returns_to_go(r, ends, 1.5)
    with pytest.raises(ValueError, match="shapes"):
        returns_to_go(r[:3], ends, 0.9)


def test_heldout_mask_keeps_episodes_whole() -> None:
    rng = np.random.default_rng(0)
    ends = np.zeros(400, dtype=bool)
    ends[9::10] = True  # 40 episodes of 10 steps
    mask = heldout_mask(ends, 0.3, rng)
    per_episode = mask.reshape(40, 10)
    assert np.all(per_episode.all(axis=1) | ~per_episode.any(axis=1))
    assert 0 < per_episode[:, 0].sum() < 40
    with pytest.raises(ValueError, match="fraction"):
        heldout_mask(ends, 1.0, rng)


def test_lstd_recovers_exact_q_of_a_chain_mdp() -> None:
    """Tabular (one-hot) features on a 3-state, 2-action MDP with a fixed policy: the
    Eq. (19) solution is Q = (I - gamma P_pi)^-1 r, the held-out residual is ~0."""
    gamma = 0.9
    n_s, n_a = 3, 2
    # deterministic transitions s' = T[s, a]; state 2 is absorbing-terminal for action 1
    trans = np.array([[1, 2], [2, 0], [0, 2]])
    reward = np.array([[0.0, 1.0], [2.0, -1.0], [0.5, 3.0]])
    terminal = np.array([[False, False], [False, False], [False, True]])
    pi = np.array([0, 1, 0])  # deterministic policy: next action of each state
    # closed form over the 6 state-action pairs
    n = n_s * n_a
    p = np.zeros((n, n))
    r = reward.reshape(-1)
    for s in range(n_s):
        for a in range(n_a):
            if not terminal[s, a]:
                s2 = trans[s, a]
                p[s * n_a + a, s2 * n_a + pi[s2]] = 1.0
    q_exact = np.linalg.solve(np.eye(n) - gamma * p, r)
    # transitions: every pair visited 5 times
    rows = [(s, a) for s in range(n_s) for a in range(n_a)] * 5
    phi = np.zeros((len(rows), n))
    phi_next = np.zeros((len(rows), n))
    rr = np.zeros(len(rows))
    disc = np.zeros(len(rows))
    term = np.zeros(len(rows), dtype=bool)
    for i, (s, a) in enumerate(rows):
        phi[i, s * n_a + a] = 1.0
        s2 = trans[s, a]
        phi_next[i, s2 * n_a + pi[s2]] = 1.0
        rr[i] = reward[s, a]
        term[i] = terminal[s, a]
        disc[i] = 0.0 if term[i] else gamma
    m = phi - disc[:, None] * phi_next
    y = rr.copy()  # alpha = 0: no entropy term
    w = lstd_weights(phi, m, y, ridge=1e-10)
    np.testing.assert_allclose(w, q_exact, rtol=1e-6, atol=1e-6)
    q = evaluate_weights("exact", w, phi, m, y, returns=phi @ q_exact, rewards=rr, terminal=term)
    assert q.heldout_residual < 1e-6
    assert q.corr_q_return == pytest.approx(1.0)
    assert q.q_terminal == pytest.approx(q_exact[2 * n_a + 1])
    # w = 0 scores a residual of exactly 1 (the scale of the metric)
    zero = evaluate_weights("zero", np.zeros(n), phi, m, y, phi @ q_exact, rr, term)
    assert zero.heldout_residual == pytest.approx(1.0)


def test_critic_quality_on_a_trained_agent() -> None:
    """End to end on the point task: every fitted critic is scored on held-out episodes;
    the fit over the whole split ranks held-out returns clearly (r > 0.3; ~0.56 here)."""
    from point_env import PointReachEnv

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict
    from klsac_core.diagnostics import critic_quality
    from klsac_core.training import train

    cfg = config_from_dict({
        "kernel": {"sigma": 0.7, "mu": 0.1, "max_size": 150},
        "critic": {"batch_size": 64, "gamma": 0.9},
        "actor": {"hidden_sizes": [32, 32], "batch_size": 64, "update_delay": 2},
        "buffer": {"capacity": 5000},
        "agent": {"warmup_steps": 100},
    })
    env = PointReachEnv()
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)
    with pytest.raises(ValueError, match="agent"):
        critic_quality(agent)
    train(env, agent, 30, seed=0)
    own = critic_quality(agent, ridges=(1e-3,), batch_size=64)
    assert [q.label for q in own] == ["as trained (w_bar, twin 1)", "whole split, ridge 0.001",
                                      "one batch of 64, ridge 0.001"]
    rebuilt = critic_quality(agent, representation="rebuilt", obs_bounds="data", sigma=0.5,
                             ridges=(1e-3,))
    for q in own + rebuilt:
        assert np.isfinite(q.heldout_residual) and q.atoms > 0
    assert own[1].corr_q_return > 0.3


def test_q_action_gradient_matches_finite_differences() -> None:
    """The actor's critic term d min(Q1, Q2)/da against central differences of the numpy
    features (``dictionary.features`` @ ``w_bar``, an independent code path)."""
    import gymnasium as gym

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict
    from klsac_core.diagnostics import q_action_gradient

    obs_space = gym.spaces.Box(-1.0, 1.0, (3,))
    act_space = gym.spaces.Box(-1.0, 1.0, (2,))
    cfg = config_from_dict({"kernel": {"sigma": 0.8, "mu": 0.05, "max_size": 150},
                            "critic": {"batch_size": 64, "gamma": 0.9},
                            "actor": {"hidden_sizes": [16], "batch_size": 32},
                            "agent": {"warmup_steps": 200}})
    agent = KLSAC(obs_space, act_space, cfg, seed=3)
    rng = np.random.default_rng(5)
    for _ in range(260):
        s = rng.uniform(-1, 1, 3)
        a = rng.uniform(-1, 1, 2)
        s2 = np.clip(s + 0.2 * np.r_[a, 0.0], -1, 1)
        agent.observe(s, a, float(-np.sum(s2[:2] ** 2)), s2, False, False)
    assert agent.warmed_up and np.any(agent.w_bar[0]) and np.any(agent.w_bar[1])
    obs = rng.uniform(-1, 1, (20, 3))
    act = rng.uniform(-0.9, 0.9, (20, 2))

    def q_min(a: np.ndarray) -> np.ndarray:
        phi = agent.dictionary.features(agent._sa(obs, a))
        return np.minimum(phi @ agent.w_bar[0], phi @ agent.w_bar[1])

    h = 1e-6
    fd = np.stack([(q_min(act + h * e) - q_min(act - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
    grad = q_action_gradient(agent, obs, act)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)
    assert np.abs(grad).max() > 1e-3  # a non-trivial critic
    with pytest.raises(ValueError, match="action"):
        q_action_gradient(agent, obs, act[:3])


def test_row_cosines_hand_values() -> None:
    from klsac_core.diagnostics import row_cosines

    a = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [2.0, 0.0]])
    b = np.array([[0.0, 3.0], [2.0, 2.0], [1.0, 0.0], [-1.0, 0.0]])
    out = row_cosines(a, b)
    np.testing.assert_allclose(out[[0, 1, 3]], [0.0, 1.0, -1.0])
    assert np.isnan(out[2])
    with pytest.raises(ValueError, match="shape"):
        row_cosines(a, b[:2])


def _brute_ranking(q: np.ndarray, g: np.ndarray) -> dict[str, float]:
    """Loop reference for ranking_agreement: Pearson on explicit rank lists, pair counting."""
    sp, agree, pairs, top, regret = [], 0, 0, [], []
    for qs, gs in zip(q, g):
        rq = [sorted(qs).index(v) for v in qs]
        rg = [sorted(gs).index(v) for v in gs]
        sp.append(np.corrcoef(rq, rg)[0, 1])
        for i in range(len(qs)):
            for j in range(len(qs)):
                if gs[i] != gs[j]:
                    pairs += 1
                    agree += (qs[i] > qs[j]) == (gs[i] > gs[j])
        best = int(np.argmax(qs))
        top.append(gs[best] == max(gs))
        regret.append(max(gs) - gs[best])
    return {"spearman": float(np.mean(sp)), "pairwise": agree / pairs, "top1": float(np.mean(top)),
            "regret": float(np.mean(regret))}


def test_ranking_agreement_matches_a_loop_reference() -> None:
    from klsac_core.diagnostics import ranking_agreement

    rng = np.random.default_rng(3)
    g = rng.normal(size=(30, 7))
    for q in (g + 0.5 * rng.normal(size=g.shape), rng.normal(size=g.shape)):
        got, ref = ranking_agreement(q, g), _brute_ranking(q, g)
        for k in ref:
            assert got[k] == pytest.approx(ref[k], abs=1e-12), k
    same = ranking_agreement(2 * g + 1, g)
    assert same["spearman"] == pytest.approx(1.0) and same["pairwise"] == 1.0 and same["top1"] == 1.0
    rev = ranking_agreement(-g, g)
    assert rev["spearman"] == pytest.approx(-1.0) and rev["pairwise"] == 0.0 and rev["top1"] == 0.0
    with pytest.raises(ValueError, match="k >= 2"):
        ranking_agreement(g[:, :1], g[:, :1])
    with pytest.raises(ValueError, match="NaN"):
        ranking_agreement(np.full_like(g, np.nan), g)


def test_q_values_is_the_twin_minimum_of_the_linear_critic() -> None:
    from point_env import PointReachEnv

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict
    from klsac_core.diagnostics import q_values
    from klsac_core.training import train

    env = PointReachEnv()
    cfg = config_from_dict({"kernel": {"max_size": 100}, "critic": {"batch_size": 64},
                            "actor": {"hidden_sizes": [16], "batch_size": 32}, "agent": {"warmup_steps": 60}})
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)
    with pytest.raises(ValueError, match="dictionary"):
        q_values(agent, np.zeros((1, 4)), np.zeros((1, 2)))
    train(env, agent, 5)
    rng = np.random.default_rng(0)
    obs, act = rng.uniform(-1, 1, (9, 4)), rng.uniform(-1, 1, (9, 2))
    atoms = agent.dictionary.atoms
    c = np.concatenate([(obs - agent.obs_normalizer.center) / agent.obs_normalizer.half_range, act], axis=1)
    phi = np.exp(-((c[:, None, :] - atoms[None]) ** 2).sum(-1) / (2 * cfg.kernel.sigma ** 2))  # Eq. (7)
    ref = np.minimum(phi @ agent.w_bar[0], phi @ agent.w_bar[1])
    np.testing.assert_allclose(q_values(agent, obs, act), ref, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="action"):
        q_values(agent, obs, act[:3])
