"""Metric helpers of Tables 3-4 and Figs. 2-5 (pure numpy, tested against hand-computed values).

Conventions:

* Episodes are numbered from 1; ``values[i]`` belongs to episode ``i + 1``.
* A per-seed window statistic is the plain mean over the window
  ``[E - before, E + after - 1]`` (:class:`~klsac_bench.config.WindowSpec`); a seed
  whose log does not cover the whole window contributes nothing (``nan``), so ragged
  logs (unfinished seeds) never bias a cell, they only lower its seed count ``n``.
* Across seeds: ``mean +- std`` over the seeds that have a value, ``std`` with ``ddof``
  degrees of freedom (0 = population std, what ``numpy.std`` and the usual RL plotting
  code use); ``std`` is ``nan`` when fewer than ``ddof + 1`` seeds have a value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from klsac_bench.config import WindowSpec

__all__ = [
    "SeedStat",
    "across_seeds",
    "bin_means",
    "curve_over_seeds",
    "moving_average",
    "window_mean",
]


def window_mean(values: ArrayLike, episode: int, window: WindowSpec) -> float:
    """Mean of ``values`` over the window around 1-based ``episode``; ``nan`` if incomplete."""
    x = np.asarray(values, dtype=float).reshape(-1)
    first, last = window.bounds(episode)
    if first < 1 or last > x.size:
        return math.nan
    return float(np.mean(x[first - 1 : last]))


@dataclass(frozen=True)
class SeedStat:
    """Mean and std of one statistic over seeds.

    Attributes:
        mean: mean over the seeds that have a value (``nan`` if none).
        std: std over those seeds (``nan`` if fewer than ``ddof + 1``).
        n: number of seeds with a value.
        per_seed: the per-seed values (``nan`` = missing), in seed order.
    """

    mean: float
    std: float
    n: int
    per_seed: tuple[float, ...]

    def to_dict(self) -> dict[str, object]:
        def clean(v: float) -> float | None:
            return None if not math.isfinite(v) else v

        return {
            "mean": clean(self.mean),
            "std": clean(self.std),
            "n": self.n,
            "per_seed": [clean(v) for v in self.per_seed],
        }


def across_seeds(values: Sequence[float], ddof: int = 0) -> SeedStat:
    """Aggregate per-seed values, ignoring ``nan`` (missing seeds)."""
    x = np.asarray(values, dtype=float).reshape(-1)
    ok = x[np.isfinite(x)]
    n = int(ok.size)
    mean = float(np.mean(ok)) if n else math.nan
    std = float(np.std(ok, ddof=ddof)) if n > ddof else math.nan
    return SeedStat(mean=mean, std=std, n=n, per_seed=tuple(float(v) for v in x))


def moving_average(values: ArrayLike, width: int) -> np.ndarray:
    """Trailing moving average: ``out[i] = mean(x[max(0, i - width + 1) : i + 1])``.

    The first ``width - 1`` points average over the episodes seen so far, so the curve
    starts at episode 1 without padding.
    """
    if width < 1:
        raise ValueError(f"width must be >= 1, got {width}")
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size == 0:
        return x.copy()
    c = np.concatenate(([0.0], np.cumsum(x)))
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(0, idx - width)
    return (c[idx] - c[lo]) / (idx - lo)


def bin_means(values: ArrayLike, bin_size: int) -> np.ndarray:
    """Means of consecutive blocks of ``bin_size`` episodes (the last block may be shorter)."""
    if bin_size < 1:
        raise ValueError(f"bin_size must be >= 1, got {bin_size}")
    x = np.asarray(values, dtype=float).reshape(-1)
    n_bins = -(-x.size // bin_size)
    return np.asarray([x[i * bin_size : (i + 1) * bin_size].mean() for i in range(n_bins)])


def curve_over_seeds(
    per_seed: Sequence[ArrayLike], ddof: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, std and count over seeds of ragged per-seed curves, aligned at index 0.

    Returns arrays as long as the longest curve; at each index only the seeds whose curve
    reaches that far count (``std`` is ``nan`` where fewer than ``ddof + 1`` do).
    """
    curves = [np.asarray(c, dtype=float).reshape(-1) for c in per_seed]
    length = max((c.size for c in curves), default=0)
    if length == 0:
        empty = np.zeros(0)
        return empty, empty, np.zeros(0, dtype=int)
    m = np.full((len(curves), length), np.nan)
    for i, c in enumerate(curves):
        m[i, : c.size] = c
    count = np.sum(np.isfinite(m), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.nansum(m, axis=0)
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        sq = np.nansum((m - mean) ** 2, axis=0)
        std = np.where(count > ddof, np.sqrt(sq / np.maximum(count - ddof, 1)), np.nan)
    return mean, std, count
