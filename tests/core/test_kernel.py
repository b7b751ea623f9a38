"""ALD dictionary (Algorithm 1, Eqs. 1-7) against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from klsac_core.kernel import ALDDictionary, gaussian_kernel, gaussian_kernel_torch


def _k_loop(x: np.ndarray, y: np.ndarray, sigma: float) -> np.ndarray:
    out = np.empty((len(x), len(y)))
    for i, a in enumerate(x):
        for j, b in enumerate(y):
            out[i, j] = np.exp(-np.sum((a - b) ** 2) / (2 * sigma**2))
    return out


def test_gaussian_kernel_matches_loop(rng: np.random.Generator) -> None:
    x, y = rng.normal(size=(7, 5)), rng.normal(size=(4, 5))
    np.testing.assert_allclose(gaussian_kernel(x, y, 0.8), _k_loop(x, y, 0.8), rtol=1e-12, atol=1e-14)
    t = gaussian_kernel_torch(torch.as_tensor(x), torch.as_tensor(y), 0.8).numpy()
    np.testing.assert_allclose(t, _k_loop(x, y, 0.8), rtol=1e-10, atol=1e-14)


def _brute_psi(atoms: list[np.ndarray], c: np.ndarray, sigma: float, jitter: float) -> float:
    """Eq. (1)/(2) solved directly: minimise z^T K z - 2 z^T k + k_vv over z by least squares
    on a freshly built Gram matrix (no inverse kept between calls)."""
    if not atoms:
        return 1.0 + jitter
    a = np.array(atoms)
    gram = _k_loop(a, a, sigma) + jitter * np.eye(len(a))
    k = _k_loop(a, c[None, :], sigma)[:, 0]
    z = np.linalg.lstsq(gram, k, rcond=None)[0]
    return float(z @ gram @ z - 2 * z @ k + 1.0 + jitter)


@pytest.mark.parametrize("sigma,mu", [(0.5, 0.2), (1.0, 0.05), (0.3, 0.6)])
def test_ald_selection_and_psi_match_brute_force(rng: np.random.Generator, sigma: float, mu: float) -> None:
    data = rng.uniform(-1, 1, size=(150, 3))
    jitter = 1e-8
    d = ALDDictionary(3, sigma, mu, jitter=jitter)
    atoms: list[np.ndarray] = []
    chosen: list[int] = []
    for i, c in enumerate(data):
        psi_ref = _brute_psi(atoms, c, sigma, jitter)
        np.testing.assert_allclose(d.psi(c)[0], max(psi_ref, 0.0), atol=1e-7)
        if psi_ref > mu:
            atoms.append(c)
            chosen.append(i)
        d.consider(c)
    assert len(d) == len(chosen) > 1
    np.testing.assert_array_equal(d.atoms, data[chosen])


def test_block_update_equals_sequential(rng: np.random.Generator) -> None:
    data = rng.uniform(-1, 1, size=(1500, 4))
    seq = ALDDictionary(4, 0.6, 0.3)
    for c in data:
        seq.consider(c)
    blk = ALDDictionary(4, 0.6, 0.3)
    stats = blk.update(data, block=128)
    assert stats.added == len(seq) == stats.size
    np.testing.assert_array_equal(blk.atoms, seq.atoms)


def test_incremental_inverse_stays_accurate(rng: np.random.Generator) -> None:
    d = ALDDictionary(6, 0.5, 0.05, max_size=1100)
    stats = d.update(rng.uniform(-1, 1, size=(3000, 6)))
    assert stats.size == 1100  # 1,100 incremental insertions
    k = d.kernel_matrix()
    err = np.linalg.norm(k @ d.kernel_inverse - np.eye(len(d)))
    assert err < 1e-6, err
    # and it equals a fresh inverse
    np.testing.assert_allclose(d.kernel_inverse, np.linalg.inv(k), atol=1e-6 * np.abs(np.linalg.inv(k)).max())


def test_max_size_and_psi_clipped(rng: np.random.Generator) -> None:
    d = ALDDictionary(2, 0.2, 0.1, max_size=10)
    stats = d.update(rng.uniform(-1, 1, size=(500, 2)))
    assert len(d) == 10 and stats.full
    assert np.all(d.psi(d.atoms) >= 0.0)  # psi of atoms is ~0 (up to rounding), clipped at 0
    np.testing.assert_allclose(d.psi(d.atoms), 0.0, atol=1e-6)


def test_features_numpy_and_torch_agree(rng: np.random.Generator) -> None:
    d = ALDDictionary(3, 0.7, 0.2)
    d.update(rng.uniform(-1, 1, size=(200, 3)))
    c = rng.uniform(-1, 1, size=(9, 3))
    ref = _k_loop(c, d.atoms, 0.7)  # Eq. (6)
    np.testing.assert_allclose(d.features(c), ref, rtol=1e-12)
    np.testing.assert_allclose(d.features(c[0]), ref[0], rtol=1e-12)
    np.testing.assert_allclose(d.features_torch(torch.as_tensor(c)).numpy(), ref, rtol=1e-10)


@pytest.mark.parametrize("sigma", [0.0, -1.0, float("nan")])
def test_bad_sigma(sigma: float) -> None:
    with pytest.raises(ValueError, match="sigma"):
        ALDDictionary(3, sigma, 0.5)


@pytest.mark.parametrize("mu", [0.0, 1.0, -0.1, 1.5])
def test_bad_mu(mu: float) -> None:
    with pytest.raises(ValueError, match="mu"):
        ALDDictionary(3, 1.0, mu)


def test_bad_inputs(rng: np.random.Generator) -> None:
    d = ALDDictionary(3, 1.0, 0.5)
    with pytest.raises(ValueError, match="empty"):
        d.features(np.zeros(3))
    with pytest.raises(ValueError, match="empty"):
        d.features_torch(torch.zeros(1, 3))
    with pytest.raises(ValueError, match="candidates"):
        d.update(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        d.update(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="NaN"):
        d.consider(np.array([0.0, np.inf, 0.0]))
    d.update(rng.uniform(-1, 1, size=(20, 3)))
    with pytest.raises(ValueError, match="trailing shape"):
        d.features(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="shape"):
        d.features_torch(torch.zeros(2, 4))


def test_novelty_residual_bounds_the_ald_residual_and_vanishes_on_atoms() -> None:
    """actor.novelty_weight's term: 1 - max phi^2 >= psi (Eq. (4), computed by the
    dictionary's own K^-1 path), 0 on atoms, close to 1 far from every atom."""
    from klsac_core.agent import novelty_residual

    rng = np.random.default_rng(0)
    d = ALDDictionary(4, 0.7, 0.05, jitter=1e-10)
    d.update(rng.uniform(-1, 1, size=(300, 4)))
    probe = np.vstack([rng.uniform(-1, 1, size=(100, 4)), rng.uniform(1.5, 2.5, size=(100, 4)),
                       d.atoms[:20], np.full((1, 4), 9.0)])
    nu = novelty_residual(torch.as_tensor(d.features(probe))).numpy()
    psi = d.psi(probe)
    assert np.all(nu >= psi - 1e-6)
    np.testing.assert_allclose(nu[200:220], 0.0, atol=1e-12)
    assert nu[-1] > 0.999
    # it tells the data region from outside it
    assert nu[:100].mean() + 0.3 < nu[100:200].mean()
