"""LS²BR critic (Eqs. 11-19) against exact soft Q^pi and independent least-squares references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from klsac_core.critic import (
    LS2BRAccumulator,
    ema_update,
    fixed_point_terms,
    soft_bellman_residual,
    solve_ridge_system,
    target_terms,
)
from klsac_core.kernel import ALDDictionary

GAMMA, ALPHA = 0.9, 0.3


def _finite_mdp(rng: np.random.Generator, ns: int = 4, na: int = 3):
    p = rng.random((ns, na, ns))
    p /= p.sum(-1, keepdims=True)
    r = rng.normal(size=(ns, na))
    pi = rng.random((ns, na)) + 0.1
    pi /= pi.sum(-1, keepdims=True)
    term = np.zeros((ns, na))
    term[0, 1] = 1.0  # one terminating (s, a)
    return p, r, pi, term


def _soft_q_value_iteration(p, r, pi, term, iters: int = 3000) -> np.ndarray:
    """Brute force: iterate the soft Bellman operator of Eqs. (9)-(10) to convergence."""
    q = np.zeros_like(r)
    for _ in range(iters):
        v = np.sum(pi * (q - ALPHA * np.log(pi)), axis=1)  # soft value, Eq. (10)
        q = r + GAMMA * (1 - term) * (p @ v)  # Eq. (9)
    return q


def _one_hot_dataset(p, r, pi, term):
    ns, na = r.shape
    d = ns * na
    phi, phi_next, rew, disc, logp = [], [], [], [], []
    for s in range(ns):
        for a in range(na):
            e = np.zeros(d)
            e[s * na + a] = 1.0
            nxt = np.zeros(d)
            lp = 0.0
            for s2 in range(ns):
                for a2 in range(na):
                    nxt[s2 * na + a2] += p[s, a, s2] * pi[s2, a2]
                    lp += p[s, a, s2] * pi[s2, a2] * np.log(pi[s2, a2])
            phi.append(e)
            phi_next.append(nxt)
            rew.append(r[s, a])
            disc.append(GAMMA * (1 - term[s, a]))
            logp.append(lp)
    return tuple(np.array(x) for x in (phi, phi_next, rew, disc, logp))


@pytest.mark.parametrize("method", ["primal", "dual", "auto"])
def test_fixed_point_equals_exact_soft_q(rng: np.random.Generator, method: str) -> None:
    p, r, pi, term = _finite_mdp(rng)
    q_ref = _soft_q_value_iteration(p, r, pi, term)
    phi, phin, rew, disc, logp = _one_hot_dataset(p, r, pi, term)
    m, y = fixed_point_terms(phi, phin, rew, disc, logp, ALPHA)
    w, info = solve_ridge_system(phi, m, y, 1e-12, method)
    assert info.relative_residual < 1e-9  # (the dual solve with lambda=1e-12 falls back to LU)
    np.testing.assert_allclose(w.reshape(r.shape), q_ref, atol=1e-8)
    assert soft_bellman_residual(m, y, w) < 1e-9


def test_target_form_iterates_to_exact_soft_q(rng: np.random.Generator) -> None:
    p, r, pi, term = _finite_mdp(rng)
    q_ref = _soft_q_value_iteration(p, r, pi, term)
    phi, phin, rew, disc, logp = _one_hot_dataset(p, r, pi, term)
    w_bar = np.zeros(phi.shape[1])
    for _ in range(400):
        m, y = target_terms(phi, phin, rew, disc, logp, ALPHA, w_bar)
        w, _ = solve_ridge_system(phi, m, y, 1e-12)
        w_bar = ema_update(w_bar, w, 1.0)
    np.testing.assert_allclose(w.reshape(r.shape), q_ref, atol=1e-8)


@pytest.mark.parametrize("n,d", [(60, 10), (20, 45)])
def test_fixed_point_matches_numpy_lstsq_reference(rng: np.random.Generator, n: int, d: int) -> None:
    phi, phin = rng.random((n, d)), rng.random((n, d))
    rew, logp = rng.normal(size=n), rng.normal(size=n)
    disc = GAMMA * (rng.random(n) > 0.2)
    lam = 1e-2
    # independent reference: A and b of Eqs. (17)-(18) by explicit sums of outer products
    a_ref = np.zeros((d, d))
    b_ref = np.zeros(d)
    for i in range(n):
        a_ref += np.outer(phi[i], phi[i] - disc[i] * phin[i]) / n
        b_ref += phi[i] * (rew[i] - disc[i] * ALPHA * logp[i]) / n
    a_ref += lam * np.eye(d)
    w_ref = np.linalg.lstsq(a_ref, b_ref, rcond=None)[0]
    m, y = fixed_point_terms(phi, phin, rew, disc, logp, ALPHA)
    for method in ("primal", "dual"):
        w, _ = solve_ridge_system(phi, m, y, lam, method)
        np.testing.assert_allclose(w, w_ref, rtol=1e-7, atol=1e-9)
    acc = LS2BRAccumulator(d)
    for s in range(0, n, 7):
        acc.add(phi[s:s + 7], m[s:s + 7], y[s:s + 7])
    w_acc, _ = acc.solve(lam)
    np.testing.assert_allclose(w_acc, w_ref, rtol=1e-7, atol=1e-9)


def test_target_form_is_ridge_regression(rng: np.random.Generator) -> None:
    n, d, lam = 40, 12, 1e-2
    phi, phin = rng.random((n, d)), rng.random((n, d))
    rew, logp, w_bar = rng.normal(size=n), rng.normal(size=n), rng.normal(size=d)
    disc = np.full(n, GAMMA)
    y_ref = rew + disc * (phin @ w_bar - ALPHA * logp)  # Eqs. (13)-(14)
    aug = np.vstack([phi, np.sqrt(n * lam) * np.eye(d)])
    w_ref = np.linalg.lstsq(aug, np.concatenate([y_ref, np.zeros(d)]), rcond=None)[0]
    m, y = target_terms(phi, phin, rew, disc, logp, ALPHA, w_bar)
    w, _ = solve_ridge_system(phi, m, y, lam)
    np.testing.assert_allclose(w, w_ref, rtol=1e-8, atol=1e-10)


def test_lstsq_fallback_on_singular_system(rng: np.random.Generator) -> None:
    n, d = 30, 10
    phi = rng.random((n, d))
    phi[:, 5:] = phi[:, :5]  # duplicated features: A is exactly singular up to lambda
    y = rng.normal(size=n)
    w, info = solve_ridge_system(phi, phi, y, 1e-300, "primal")
    assert info.method == "lstsq"
    assert np.all(np.isfinite(w))
    # the least-squares answer still fits the data as well as any solution can
    w_ref = np.linalg.lstsq(phi, y, rcond=None)[0]
    np.testing.assert_allclose(phi @ w, phi @ w_ref, atol=1e-6)


def test_bad_inputs() -> None:
    phi = np.ones((4, 3))
    with pytest.raises(ValueError, match="phi_next"):
        fixed_point_terms(phi, np.ones((4, 2)), np.ones(4), np.ones(4), np.ones(4), 0.1)
    with pytest.raises(ValueError, match="reward"):
        fixed_point_terms(phi, phi, np.array([1.0, np.nan, 0, 0]), np.ones(4), np.ones(4), 0.1)
    with pytest.raises(ValueError, match="ridge"):
        solve_ridge_system(phi, phi, np.ones(4), 0.0)
    with pytest.raises(ValueError, match="w_bar"):
        target_terms(phi, phi, np.ones(4), np.ones(4), np.ones(4), 0.1, np.ones(2))
    with pytest.raises(ValueError, match="no samples"):
        LS2BRAccumulator(3).solve(1e-3)


def test_grad_action_of_q_matches_finite_differences(rng: np.random.Generator) -> None:
    obs_dim, act_dim = 5, 3
    d = ALDDictionary(obs_dim + act_dim, 0.9, 0.2)
    d.update(rng.uniform(-1, 1, size=(300, obs_dim + act_dim)))
    w = rng.normal(size=len(d))
    s = rng.uniform(-1, 1, size=(6, obs_dim))
    a = rng.uniform(-0.9, 0.9, size=(6, act_dim))
    a_t = torch.tensor(a, requires_grad=True)
    q = d.features_torch(torch.cat([torch.as_tensor(s), a_t], dim=1)) @ torch.as_tensor(w)  # Eq. (11)
    q.sum().backward()
    grad = a_t.grad.numpy()
    eps = 1e-6
    fd = np.zeros_like(a)
    for j in range(act_dim):
        e = np.zeros(act_dim)
        e[j] = eps
        qp = d.features(np.concatenate([s, a + e], 1)) @ w
        qm = d.features(np.concatenate([s, a - e], 1)) @ w
        fd[:, j] = (qp - qm) / (2 * eps)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)
