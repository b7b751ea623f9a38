"""Tanh-squashed Gaussian actor (Eq. 23) and its log-probability correction."""

from __future__ import annotations

import numpy as np
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from klsac_core.actor import SquashedGaussianActor, gaussian_log_prob, squashed_gaussian_log_prob


def test_log_prob_matches_torch_distributions() -> None:
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(50, 3, generator=g, dtype=torch.float64)
    log_std = torch.randn(50, 3, generator=g, dtype=torch.float64) * 0.5
    u = mean + torch.randn(50, 3, generator=g, dtype=torch.float64) * log_std.exp()
    ref = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform()]).log_prob(torch.tanh(u)).sum(-1)
    np.testing.assert_allclose(squashed_gaussian_log_prob(u, mean, log_std).numpy(), ref.numpy(), rtol=1e-9, atol=1e-9)


def test_gaussian_log_prob_matches_torch_normal() -> None:
    g = torch.Generator().manual_seed(1)
    mean = torch.randn(50, 3, generator=g, dtype=torch.float64) * 3.0  # saturated means too
    log_std = torch.randn(50, 3, generator=g, dtype=torch.float64) * 0.5
    u = mean + torch.randn(50, 3, generator=g, dtype=torch.float64) * log_std.exp()
    ref = Normal(mean, log_std.exp()).log_prob(u).sum(-1)
    np.testing.assert_allclose(gaussian_log_prob(u, mean, log_std).numpy(), ref.numpy(), rtol=1e-12, atol=1e-12)


def test_sample_pre_tanh_is_the_draw_of_sample() -> None:
    actor = _actor(0)
    obs = torch.rand(16, 4) * 2 - 1
    a, logp = actor.sample(obs, torch.Generator().manual_seed(5))
    u, mean, log_std = actor.sample_pre_tanh(obs, torch.Generator().manual_seed(5))
    assert torch.equal(torch.tanh(u), a) and torch.equal(squashed_gaussian_log_prob(u, mean, log_std), logp)


def test_log_prob_is_a_density_1d() -> None:
    # integrate pi(a) over a in (-1, 1) numerically: must be 1
    a = torch.linspace(-1 + 1e-6, 1 - 1e-6, 200_001, dtype=torch.float64)
    u = torch.atanh(a)
    lp = squashed_gaussian_log_prob(u[:, None], torch.tensor([[0.4]], dtype=torch.float64),
                                    torch.tensor([[-0.3]], dtype=torch.float64))
    integral = torch.trapezoid(lp.exp(), a).item()
    assert abs(integral - 1.0) < 1e-3


def _actor(seed: int) -> SquashedGaussianActor:
    return SquashedGaussianActor(4, 2, (128, 256, 256), -5.0, 2.0, torch.Generator().manual_seed(seed))


def test_architecture_and_seeded_init() -> None:
    a1, a2, a3 = _actor(1), _actor(1), _actor(2)
    widths = [m.out_features for m in a1.modules() if isinstance(m, torch.nn.Linear)]
    assert widths == [128, 256, 256, 4]  # Table 1 hidden widths; head = mean and log-std
    for p1, p2 in zip(a1.parameters(), a2.parameters()):
        assert torch.equal(p1, p2)
    assert not all(torch.equal(p1, p3) for p1, p3 in zip(a1.parameters(), a3.parameters()))


def test_sample_range_and_reparameterisation() -> None:
    actor = _actor(0)
    obs = torch.rand(64, 4) * 2 - 1
    a, logp = actor.sample(obs, torch.Generator().manual_seed(3))
    assert a.shape == (64, 2) and logp.shape == (64,)
    assert torch.all(a.abs() < 1)
    logp.sum().backward()  # gradient reaches the parameters (Eq. 21)
    assert all(p.grad is not None for p in actor.parameters())
    det, _ = actor.sample(obs, None, deterministic=True)
    mean, _ = actor(obs)
    assert torch.allclose(det, torch.tanh(mean))
