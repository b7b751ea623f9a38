"""LS²BR critic: linear soft Q-function on kernel features, solved in closed form (Eqs. 11-19).

Two forms are supported (see ``README.md``):

* ``fixed_point`` -- the paper's Eq. (19). With ``Q = w^T phi`` and the next-state value
  evaluated with the *same* ``w``, setting the expected update of Eq. (16) to zero gives
  ``A w = b`` with ``A = E[phi (phi - gamma m phi')^T] + lambda I`` (Eq. 17) and
  ``b = E[phi (r - gamma m alpha log pi(a'|s'))]`` (Eq. 18), ``m = 1 - terminated``.
  This is the TD (LSTD) fixed point; the target weights do not enter the solve.
* ``target`` -- Eqs. (13)-(14) taken literally: the Bellman target uses the target weights,
  ``y = r + gamma m (phi'^T w_bar - alpha log pi(a'|s'))``, and ``w`` is the ridge regression
  of ``y`` on ``phi``: ``A = E[phi phi^T] + lambda I``, ``b = E[phi y]``. Iterating it with
  ``w_bar <- w`` converges to the same fixed point as ``fixed_point`` (for one-hot features,
  the exact soft ``Q^pi``).

Both reduce to ``w = (Phi^T M / N + lambda I)^-1 Phi^T y / N`` for some ``(M, y)``, which is
solved by :func:`solve_ridge_system`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "LS2BRAccumulator",
    "SolveInfo",
    "ema_update",
    "fixed_point_terms",
    "ls2br_system",
    "soft_bellman_residual",
    "solve_ridge_system",
    "target_terms",
]

_RESIDUAL_TOL = 1e-6


@dataclass(frozen=True)
class SolveInfo:
    """How a linear system was solved.

    Attributes:
        method: ``"dual"`` (Woodbury, N x N system), ``"primal"`` (d x d LU) or ``"lstsq"``
            (least-squares fallback after a failed or inaccurate direct solve).
        relative_residual: ``||A w - b|| / ||b||`` of the returned solution.
    """

    method: str
    relative_residual: float


def _check_batch(phi: np.ndarray, phi_next: np.ndarray, reward: np.ndarray,
                 discount: np.ndarray, next_log_prob: np.ndarray) -> None:
    if phi.ndim != 2:
        raise ValueError(f"phi: expected (N, d), got shape {phi.shape}")
    n, d = phi.shape
    if phi_next.shape != (n, d):
        raise ValueError(f"phi_next: expected shape {(n, d)}, got {phi_next.shape}")
    for name, arr in (("reward", reward), ("discount", discount), ("next_log_prob", next_log_prob)):
        if arr.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    for name, arr in (("phi", phi), ("phi_next", phi_next), ("reward", reward),
                      ("discount", discount), ("next_log_prob", next_log_prob)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: contains NaN or inf")


def fixed_point_terms(
    phi: np.ndarray,
    phi_next: np.ndarray,
    reward: np.ndarray,
    discount: np.ndarray,
    next_log_prob: np.ndarray,
    alpha: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Row terms ``(M, y)`` of Eqs. (17)-(18): ``A = Phi^T M / N``, ``b = Phi^T y / N``.

    Args:
        phi: ``(N, d)`` features ``phi(c)`` of the sampled pairs.
        phi_next: ``(N, d)`` next features ``phi(c')``, averaged over K samples ``a' ~ pi``.
        reward: ``(N,)`` (scaled) rewards.
        discount: ``(N,)`` ``gamma * (1 - terminated)`` (truncation is *not* termination).
        next_log_prob: ``(N,)`` ``log pi(a'|s')`` averaged over the same K samples.
        alpha: entropy temperature.

    Returns:
        ``M = phi - discount phi'`` and ``y = r - discount alpha log pi(a'|s')``.
    """
    _check_batch(phi, phi_next, reward, discount, next_log_prob)
    m = phi - discount[:, None] * phi_next
    y = reward - discount * alpha * next_log_prob
    return m, y


def target_terms(
    phi: np.ndarray,
    phi_next: np.ndarray,
    reward: np.ndarray,
    discount: np.ndarray,
    next_log_prob: np.ndarray,
    alpha: float,
    w_bar: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Row terms ``(M, y)`` of the target form, Eqs. (13)-(14).

    The target ``y = r + discount (phi'^T w_bar - alpha log pi(a'|s'))`` is the soft Bellman
    backup of Eq. (13) with the soft value of Eq. (14) under the target weights; ``M = phi``
    so the solve is a ridge regression of ``y`` on ``phi``.
    """
    _check_batch(phi, phi_next, reward, discount, next_log_prob)
    if w_bar.shape != (phi.shape[1],):
        raise ValueError(f"w_bar: expected shape ({phi.shape[1]},), got {w_bar.shape}")
    v_next = phi_next @ w_bar - alpha * next_log_prob  # Eq. (14)
    y = reward + discount * v_next  # Eq. (13)
    return phi, y


def ls2br_system(phi: np.ndarray, m: np.ndarray, y: np.ndarray, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Explicit ``A = Phi^T M / N + lambda I`` and ``b = Phi^T y / N`` (Eqs. (17)-(18))."""
    n, d = phi.shape
    a = phi.T @ m / n
    a[np.diag_indices(d)] += ridge
    b = phi.T @ y / n
    return a, b


def _relative_residual(a_apply: np.ndarray, b: np.ndarray) -> float:
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(a_apply - b)) / max(nb, 1e-300)


def solve_ridge_system(
    phi: np.ndarray, m: np.ndarray, y: np.ndarray, ridge: float, method: str = "auto"
) -> tuple[np.ndarray, SolveInfo]:
    """Least-squares solution ``w* = A^-1 b`` of Eq. (19), ``A = Phi^T M/N + lambda I``.

    ``"primal"`` forms ``A`` (d x d) and uses LU. ``"dual"`` uses the push-through identity
    ``(lambda I + Phi^T M / N)^-1 = (I - Phi^T (N lambda I + M Phi^T)^-1 M) / lambda``, an
    ``N x N`` solve that is cheaper when ``N < d``. ``"auto"`` picks the smaller system.
    A result is accepted when ``||A w - b|| <= 1e-6 ||b||``; an inaccurate dual solve falls
    back to the primal LU, and a singular or inaccurate LU to ``numpy.linalg.lstsq``.

    Args:
        phi: ``(N, d)``.
        m: ``(N, d)`` (see :func:`fixed_point_terms` / :func:`target_terms`).
        y: ``(N,)``.
        ridge: lambda > 0.
        method: ``"auto"``, ``"primal"`` or ``"dual"``.
    """
    if method not in ("auto", "primal", "dual"):
        raise ValueError(f"method: must be 'auto', 'primal' or 'dual', got {method!r}")
    if not np.isfinite(ridge) or ridge <= 0:
        raise ValueError(f"ridge: must be > 0, got {ridge!r}")
    n, d = phi.shape
    if m.shape != (n, d) or y.shape != (n,):
        raise ValueError(f"m, y: expected shapes {(n, d)} and ({n},), got {m.shape} and {y.shape}")
    if method == "auto":
        method = "dual" if n < d else "primal"
    b = phi.T @ y / n
    if method == "dual":
        try:
            s = m @ phi.T
            s[np.diag_indices(n)] += n * ridge
            w = (b - phi.T @ np.linalg.solve(s, m @ b)) / ridge
            if np.all(np.isfinite(w)):
                rel = _relative_residual(phi.T @ (m @ w) / n + ridge * w, b)
                if rel <= _RESIDUAL_TOL:
                    return w, SolveInfo("dual", rel)
        except np.linalg.LinAlgError:
            pass
    # primal LU (also the fallback of an inaccurate dual solve, e.g. for a tiny ridge)
    a, _ = ls2br_system(phi, m, y, ridge)
    return _solve_primal(a, b)


def _solve_primal(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, SolveInfo]:
    """``w* = A^-1 b`` (Eq. (19)) by LU; least squares when LU fails or is inaccurate."""
    try:
        w = np.linalg.solve(a, b)
        if np.all(np.isfinite(w)):
            rel = _relative_residual(a @ w, b)
            if rel <= _RESIDUAL_TOL:
                return w, SolveInfo("primal", rel)
    except np.linalg.LinAlgError:
        pass
    w = np.linalg.lstsq(a, b, rcond=None)[0]
    return w, SolveInfo("lstsq", _relative_residual(a @ w, b))


class LS2BRAccumulator:
    """Accumulates ``A`` and ``b`` of Eqs. (17)-(18) chunk by chunk (whole-buffer mode)."""

    def __init__(self, d: int) -> None:
        self.d = d
        self.a_sum = np.zeros((d, d))
        self.b_sum = np.zeros(d)
        self.count = 0

    def add(self, phi: np.ndarray, m: np.ndarray, y: np.ndarray) -> None:
        """Add ``Phi^T M`` and ``Phi^T y`` of one chunk."""
        self.a_sum += phi.T @ m
        self.b_sum += phi.T @ y
        self.count += phi.shape[0]

    def solve(self, ridge: float) -> tuple[np.ndarray, SolveInfo]:
        """``w* = (A_sum/N + lambda I)^-1 b_sum/N`` (Eq. (19)), LU with lstsq fallback."""
        if self.count == 0:
            raise ValueError("LS2BRAccumulator: no samples accumulated")
        a = self.a_sum / self.count
        a[np.diag_indices(self.d)] += ridge
        return _solve_primal(a, self.b_sum / self.count)


def soft_bellman_residual(m: np.ndarray, y: np.ndarray, w: np.ndarray) -> float:
    """RMS soft Bellman residual ``sqrt(mean((Q(c) - T^pi Q(c))^2))`` of Eq. (12).

    With ``(M, y)`` from :func:`fixed_point_terms`, ``M w - y = Q_w(c) - r - gamma m
    (Q_w(c') - alpha log pi)``; from :func:`target_terms` it is the residual to the target.
    """
    r = m @ w - y
    return float(np.sqrt(np.mean(r * r)))


def ema_update(w_bar: np.ndarray, w: np.ndarray, tau: float) -> np.ndarray:
    """Target weights as an exponential moving average, ``w_bar <- (1-tau) w_bar + tau w*``
    (Section 3.2 / Fig. 1). Returns the new array."""
    if w_bar.shape != w.shape:
        raise ValueError(f"w_bar: shape {w_bar.shape} differs from w {w.shape}")
    return (1.0 - tau) * w_bar + tau * w
