"""Tanh-squashed Gaussian actor (Table 1, Eqs. 20-23)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

__all__ = [
    "SquashedGaussianActor",
    "actor_shapes",
    "entropy_log_prob",
    "gaussian_log_prob",
    "init_linear_",
    "squashed_gaussian_log_prob",
]

_LOG_2 = math.log(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def init_linear_(layer: nn.Linear, generator: torch.Generator) -> None:
    """PyTorch's default ``nn.Linear`` init (U(-1/sqrt(fan_in), 1/sqrt(fan_in))) drawn from an
    explicit generator instead of the global RNG."""
    bound = 1.0 / math.sqrt(layer.in_features)
    with torch.no_grad():
        layer.weight.copy_(
            (torch.rand(layer.weight.shape, generator=generator, dtype=layer.weight.dtype) * 2 - 1) * bound
        )
        if layer.bias is not None:
            layer.bias.copy_(
                (torch.rand(layer.bias.shape, generator=generator, dtype=layer.bias.dtype) * 2 - 1) * bound
            )


def _gaussian_terms(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Per-dimension ``log N(u_i; mean_i, std_i)``."""
    z = (u - mean) * torch.exp(-log_std)
    return -0.5 * z * z - log_std - _LOG_SQRT_2PI


def gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``log N(u; mean, std)`` of the pre-tanh sample, summed over the action dimensions:
    the first term of :func:`squashed_gaussian_log_prob` without the tanh correction."""
    return _gaussian_terms(u, mean, log_std).sum(-1)


def squashed_gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``log pi(a|s)`` of ``a = tanh(u)``, ``u = mean + eps * std`` (Eq. (23)).

    ``log pi(a|s) = sum_i [log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2)]`` with the
    numerically stable ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))``.
    """
    correction = 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))
    return (_gaussian_terms(u, mean, log_std) - correction).sum(-1)


def entropy_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, entropy: str) -> torch.Tensor:
    """The ``log pi`` of ``actor.entropy``: :func:`squashed_gaussian_log_prob` (``"squashed"``)
    or :func:`gaussian_log_prob` (``"gaussian"``)."""
    if entropy == "gaussian":
        return gaussian_log_prob(u, mean, log_std)
    return squashed_gaussian_log_prob(u, mean, log_std)


class SquashedGaussianActor(nn.Module):
    """MLP ``obs -> (mean, log_std)`` with ReLU hidden layers and a tanh-squashed sample.

    Table 1 lists 128-256-256 ReLU layers and a 6-unit tanh output; here the last layer
    outputs the Gaussian mean and log-std of the pre-tanh action (SAC parameterisation) and
    the tanh is applied to the sample.

    Args:
        obs_dim: observation dimension (inputs are normalised observations in [-1, 1]).
        act_dim: action dimension.
        hidden_sizes: hidden widths.
        log_std_min / log_std_max: clamp of the log-std output.
        generator: explicit generator for the parameter initialisation.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int],
        log_std_min: float,
        log_std_max: float,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.log_std_min = float(log_std_min)
        self.log_std_max = float(log_std_max)
        layers: list[nn.Module] = []
        width = self.obs_dim
        for h in self.hidden_sizes:
            lin = nn.Linear(width, h)
            init_linear_(lin, generator)
            layers += [lin, nn.ReLU()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, 2 * self.act_dim)
        init_linear_(self.head, generator)

    def set_initial_std(self, std: float) -> None:
        """Start every state's pre-tanh std at ``std``: the head's log-std rows get zero
        weights and bias ``log std`` (the mean rows keep their initialisation). Behaviour
        cloning fits the mean only, so the std stays there until the Eq. (20) step moves it."""
        if not std > 0 or not self.log_std_min <= math.log(std) <= self.log_std_max:
            raise ValueError(f"actor.init_std: must be in [exp(log_std_min), exp(log_std_max)], got {std!r}")
        with torch.no_grad():
            self.head.weight[self.act_dim:].zero_()
            self.head.bias[self.act_dim:].fill_(math.log(std))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return the pre-tanh Gaussian ``(mean, log_std)`` for normalised ``obs``."""
        out = self.head(self.body(obs))
        mean, log_std = out.split(self.act_dim, dim=-1)
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised sample ``a = tanh(mean + eps std)`` (Eq. (23)) and its log-prob.

        ``deterministic=True`` returns ``tanh(mean)`` (log-prob then refers to ``u = mean``).
        Gradients flow through ``mean`` and ``std`` (Eq. (21)).
        """
        u, mean, log_std = self.sample_pre_tanh(obs, generator, deterministic)
        return torch.tanh(u), squashed_gaussian_log_prob(u, mean, log_std)

    def sample_pre_tanh(
        self, obs: torch.Tensor, generator: torch.Generator | None, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(u, mean, log_std)`` with ``u = mean + eps std`` (the same draw as :meth:`sample`)."""
        mean, log_std = self(obs)
        if deterministic:
            return mean, mean, log_std
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + eps * torch.exp(log_std), mean, log_std

    def config_dict(self) -> dict[str, object]:
        return {
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "hidden_sizes": list(self.hidden_sizes),
            "log_std_min": self.log_std_min,
            "log_std_max": self.log_std_max,
        }


def actor_shapes(obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], log_std_min: float,
                 log_std_max: float) -> dict[str, tuple[int, ...]]:
    """Parameter name -> shape of the :class:`SquashedGaussianActor` these arguments build,
    without allocating it (meta device): checkpoint loaders compare it with the stored
    tensors before any memory is taken."""
    with torch.device("meta"):
        actor = SquashedGaussianActor(obs_dim, act_dim, hidden_sizes, log_std_min, log_std_max,
                                      generator=torch.Generator())
    return {k: tuple(v.shape) for k, v in actor.state_dict().items()}
