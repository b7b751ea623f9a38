"""Affine normalisation of box-bounded vectors to ``[-1, 1]`` (Section 3.1: ``c`` is the
concatenation of the *normalised* state and action)."""

from __future__ import annotations

import numpy as np
import torch

from .validation import as_float_array

__all__ = ["BoxNormalizer"]


class BoxNormalizer:
    """Maps ``x`` in ``[low, high]`` to ``[-1, 1]`` per dimension and clips out-of-range values.

    Dimensions with infinite bounds must be fitted from data (:meth:`fit`) before use.

    Args:
        low: lower bounds, shape ``(n,)`` (may contain ``-inf``).
        high: upper bounds, shape ``(n,)`` (may contain ``+inf``).
        name: used in error messages.
    """

    def __init__(self, low: np.ndarray, high: np.ndarray, name: str = "obs") -> None:
        low = np.asarray(low, dtype=np.float64).reshape(-1)
        high = np.asarray(high, dtype=np.float64).reshape(-1)
        if low.shape != high.shape:
            raise ValueError(f"{name}: low and high shapes differ: {low.shape} vs {high.shape}")
        if np.any(np.isnan(low)) or np.any(np.isnan(high)):
            raise ValueError(f"{name}: bounds contain NaN")
        finite = np.isfinite(low) & np.isfinite(high)
        if np.any(high[finite] <= low[finite]):
            raise ValueError(f"{name}: every finite bound needs high > low")
        self.name = name
        self.low = low.copy()
        self.high = high.copy()
        self._update()

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    @property
    def is_fitted(self) -> bool:
        """True when every dimension has finite bounds."""
        return bool(np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high)))

    def _update(self) -> None:
        with np.errstate(invalid="ignore"):
            self.center = np.where(self.is_finite_mask(), 0.5 * (self.high + self.low), 0.0)
            self.half_range = np.where(self.is_finite_mask(), 0.5 * (self.high - self.low), 1.0)
        self._center_t = torch.as_tensor(self.center, dtype=torch.float32)
        self._half_t = torch.as_tensor(self.half_range, dtype=torch.float32)

    def is_finite_mask(self) -> np.ndarray:
        return np.isfinite(self.low) & np.isfinite(self.high)

    def fit(self, data: np.ndarray, margin: float = 0.1, replace_finite: bool = False,
            min_span: float = 0.0) -> None:
        """Replace infinite bounds by the data range widened by ``margin`` (relative).

        Finite declared bounds are kept as declared, unless ``replace_finite``: then every
        dimension gets the data range (for spaces whose declared box is much wider than the
        region the task visits). A fitted range narrower than ``min_span`` is widened to it,
        about its centre: a dimension that is constant in the data (the table height of
        every target) would otherwise map a millimetre to the whole of ``[-1, 1]``.
        """
        data = as_float_array(data, self.name, trailing=(self.dim,))
        data = data.reshape(-1, self.dim)
        if data.shape[0] == 0:
            raise ValueError(f"{self.name}: cannot fit bounds from an empty array")
        lo, hi = data.min(axis=0), data.max(axis=0)
        span = np.maximum(hi - lo, 1e-6)
        lo, hi = lo - margin * span, hi + margin * span
        if min_span > 0.0:
            mid, half = 0.5 * (lo + hi), 0.5 * np.maximum(hi - lo, min_span)
            lo, hi = mid - half, mid + half
        mask = np.ones(self.dim, dtype=bool) if replace_finite else ~self.is_finite_mask()
        self.low = np.where(mask, lo, self.low)
        self.high = np.where(mask, hi, self.high)
        self._update()

    def _require_fitted(self) -> None:
        if not self.is_fitted:
            raise ValueError(
                f"{self.name}: bounds are infinite in some dimensions; fit() them from data first"
            )

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """``clip((x - center) / half_range, -1, 1)`` in float64."""
        self._require_fitted()
        return np.clip((np.asarray(x, dtype=np.float64) - self.center) / self.half_range, -1.0, 1.0)

    def normalize_torch(self, x: torch.Tensor) -> torch.Tensor:
        """Torch version of :meth:`normalize` (dtype of ``x`` kept)."""
        self._require_fitted()
        c = self._center_t.to(x.dtype)
        h = self._half_t.to(x.dtype)
        return torch.clamp((x - c) / h, -1.0, 1.0)

    def denormalize(self, y: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalize` for ``y`` in ``[-1, 1]``."""
        self._require_fitted()
        return np.asarray(y, dtype=np.float64) * self.half_range + self.center
