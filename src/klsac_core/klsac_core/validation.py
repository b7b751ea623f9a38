"""Input checks shared by the core modules (all raise :class:`ValueError` naming the input)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_float_array", "check_finite_scalar"]


def as_float_array(
    x: Any, name: str, trailing: tuple[int, ...] = (), ndim: tuple[int, ...] | None = None
) -> np.ndarray:
    """Convert ``x`` to a float64 array and check its trailing shape and finiteness.

    Args:
        x: array-like input.
        name: argument name used in error messages.
        trailing: required trailing dimensions (e.g. ``(obs_dim,)``).
        ndim: allowed numbers of dimensions (``None``: any with the right trailing dims).

    Raises:
        ValueError: wrong shape, non-numeric, NaN or inf entries.
    """
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: not a numeric array ({err})") from err
    if ndim is not None and arr.ndim not in ndim:
        raise ValueError(f"{name}: expected ndim in {ndim}, got shape {arr.shape}")
    if trailing:
        k = len(trailing)
        if arr.ndim < k or tuple(arr.shape[-k:]) != tuple(trailing):
            raise ValueError(f"{name}: expected trailing shape {trailing}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def check_finite_scalar(x: Any, name: str) -> float:
    """Return ``float(x)`` or raise ValueError if it is not a finite real scalar."""
    try:
        value = float(x)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: not a real scalar ({x!r})") from err
    if not np.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return value
