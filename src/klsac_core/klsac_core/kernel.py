"""Sparse Gaussian-kernel features by approximate linear dependency (Algorithm 1, Eqs. 1-7).

The dictionary keeps the inverse of its (jittered) kernel matrix and updates it with the
block-inverse formula when an atom joins, so testing a candidate costs ``O(d^2)`` and an
insertion ``O(d^2)``; the matrix is never re-inverted per sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from .validation import as_float_array

__all__ = [
    "ALDDictionary",
    "ALDStats",
    "gaussian_kernel",
    "gaussian_kernel_torch",
]


def gaussian_kernel(x: np.ndarray, y: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian kernel matrix ``k(x_i, y_j) = exp(-||x_i - y_j||^2 / (2 sigma^2))``, Eq. (7).

    Args:
        x: ``(n, D)`` array.
        y: ``(m, D)`` array.
        sigma: kernel width (> 0).

    Returns:
        ``(n, m)`` float64 kernel matrix.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    sq = (
        np.einsum("ij,ij->i", x, x)[:, None]
        + np.einsum("ij,ij->i", y, y)[None, :]
        - 2.0 * (x @ y.T)
    )
    np.maximum(sq, 0.0, out=sq)
    sq *= -0.5 / (sigma * sigma)
    return np.exp(sq, out=sq)


def gaussian_kernel_torch(x: torch.Tensor, y: torch.Tensor, sigma: float) -> torch.Tensor:
    """Torch version of :func:`gaussian_kernel` (Eq. (7)), differentiable in ``x`` and ``y``."""
    sq = (x * x).sum(-1, keepdim=True) + (y * y).sum(-1)[None, :] - 2.0 * (x @ y.T)
    return torch.exp(sq.clamp_min(0.0) * (-0.5 / (sigma * sigma)))


@dataclass(frozen=True)
class ALDStats:
    """Outcome of one :meth:`ALDDictionary.update` pass."""

    candidates: int
    added: int
    size: int
    full: bool
    seconds: float


class ALDDictionary:
    """Kernel dictionary built by ALD analysis (Algorithm 1) with incremental inverse.

    Args:
        dim: dimension ``D`` of the (normalised) state-action vectors ``c``.
        sigma: Gaussian kernel width (> 0).
        mu: ALD threshold in (0, 1); a candidate joins when ``psi > mu`` (Algorithm 1).
        max_size: optional cap on the number of atoms.
        jitter: diagonal added to the kernel matrix (``K + jitter I``).

    Raises:
        ValueError: ``dim < 1``, ``sigma <= 0``, ``mu`` outside (0, 1), bad ``max_size``.
    """

    def __init__(
        self,
        dim: int,
        sigma: float,
        mu: float,
        max_size: int | None = None,
        jitter: float = 1e-8,
    ) -> None:
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ValueError(f"dim: must be a positive integer, got {dim!r}")
        if not np.isfinite(sigma) or sigma <= 0:
            raise ValueError(f"sigma: kernel width must be > 0, got {sigma!r}")
        if not np.isfinite(mu) or not 0.0 < mu < 1.0:
            raise ValueError(f"mu: ALD threshold must lie in (0, 1), got {mu!r}")
        if max_size is not None and (not isinstance(max_size, (int, np.integer)) or max_size < 1):
            raise ValueError(f"max_size: must be a positive integer or None, got {max_size!r}")
        if not np.isfinite(jitter) or jitter < 0:
            raise ValueError(f"jitter: must be >= 0, got {jitter!r}")
        self.dim = int(dim)
        self.sigma = float(sigma)
        self.mu = float(mu)
        self.max_size = None if max_size is None else int(max_size)
        self.jitter = float(jitter)
        self._n = 0
        cap = 64 if self.max_size is None else min(64, self.max_size)
        self._atoms = np.zeros((cap, self.dim))
        self._kinv = np.zeros((cap, cap))
        self._torch_cache: dict[torch.dtype, torch.Tensor] = {}
        self.version = 0  # bumped on every change, lets users re-sync cached copies

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return self._n

    @property
    def size(self) -> int:
        return self._n

    @property
    def atoms(self) -> np.ndarray:
        """``(d, D)`` view of the dictionary elements ``c_{l_1..l_d}``."""
        return self._atoms[: self._n]

    @property
    def kernel_inverse(self) -> np.ndarray:
        """``(d, d)`` view of the maintained ``(K + jitter I)^-1``."""
        return self._kinv[: self._n, : self._n]

    @property
    def full(self) -> bool:
        return self.max_size is not None and self._n >= self.max_size

    def kernel_matrix(self) -> np.ndarray:
        """Explicit jittered kernel matrix ``K + jitter I`` of the atoms (for checks)."""
        k = gaussian_kernel(self.atoms, self.atoms, self.sigma)
        k[np.diag_indices_from(k)] += self.jitter
        return k

    def inverse_error(self) -> float:
        """Frobenius norm ``||K K^-1 - I||`` (numerical health of the incremental inverse)."""
        if self._n == 0:
            return 0.0
        return float(np.linalg.norm(self.kernel_matrix() @ self.kernel_inverse - np.eye(self._n)))

    # ------------------------------------------------------------------ ALD test
    def _check_candidates(self, c: np.ndarray, name: str = "c") -> np.ndarray:
        arr = as_float_array(c, name, trailing=(self.dim,), ndim=(1, 2))
        return arr.reshape(-1, self.dim)

    def psi(self, c: np.ndarray) -> np.ndarray:
        """ALD residual ``psi = k_vv - k^T z``, ``z = K^-1 k`` (Eqs. (2)-(5)), clipped at 0.

        Args:
            c: ``(D,)`` or ``(n, D)`` normalised state-action vectors.

        Returns:
            ``(n,)`` residuals w.r.t. the current dictionary (``k_vv`` if it is empty).
        """
        cc = self._check_candidates(c)
        return self._psi_batch(cc)

    def _psi_batch(self, cc: np.ndarray) -> np.ndarray:
        kvv = 1.0 + self.jitter
        if self._n == 0:
            return np.full(cc.shape[0], kvv)
        kb = gaussian_kernel(cc, self.atoms, self.sigma)  # (n, d)  Eq. (3)
        z = kb @ self.kernel_inverse  # K^-1 symmetric: rows are z^T, Eq. (5)
        psi = kvv - np.einsum("ij,ij->i", kb, z)  # Eq. (4)
        return np.maximum(psi, 0.0)

    def _grow_storage(self) -> None:
        cap = self._atoms.shape[0]
        new_cap = cap * 2 if self.max_size is None else min(cap * 2, self.max_size)
        atoms = np.zeros((new_cap, self.dim))
        atoms[:cap] = self._atoms
        kinv = np.zeros((new_cap, new_cap))
        kinv[:cap, :cap] = self._kinv
        self._atoms, self._kinv = atoms, kinv

    def _insert(self, c: np.ndarray, k: np.ndarray, z: np.ndarray, psi: float) -> None:
        """Block-inverse update of ``(K + jitter I)^-1`` after appending ``c`` (O(d^2))."""
        n = self._n
        if n == self._atoms.shape[0]:
            self._grow_storage()
        del k  # only z and psi are needed by the update
        inv_psi = 1.0 / psi
        kinv = self._kinv
        if n:
            kinv[:n, :n] += np.outer(z, z) * inv_psi
            kinv[:n, n] = -z * inv_psi
            kinv[n, :n] = -z * inv_psi
        kinv[n, n] = inv_psi
        self._atoms[n] = c
        self._n = n + 1
        self._torch_cache.clear()
        self.version += 1

    def consider(self, c: np.ndarray) -> bool:
        """Run the ALD test on one candidate and add it when ``psi > mu`` (Algorithm 1, l. 3-5).

        Returns:
            True when the candidate joined the dictionary.
        """
        cc = self._check_candidates(c)
        if cc.shape[0] != 1:
            raise ValueError(f"c: consider() takes a single vector, got shape {np.shape(c)}")
        return self._consider_one(cc[0])

    def _consider_one(self, c: np.ndarray) -> bool:
        if self.full:
            return False
        kvv = 1.0 + self.jitter
        n = self._n
        if n == 0:
            k = np.zeros(0)
            z = np.zeros(0)
            psi = kvv
        else:
            k = gaussian_kernel(c[None, :], self.atoms, self.sigma)[0]  # Eq. (3)
            z = self.kernel_inverse @ k  # Eq. (5)
            psi = max(kvv - float(k @ z), 0.0)  # Eq. (4), clipped at 0
        if psi > self.mu:
            self._insert(c, k, z, psi)
            return True
        return False

    def update(self, candidates: np.ndarray, block: int = 256) -> ALDStats:
        """Algorithm 1 over ``candidates`` in order, growing the current dictionary.

        Candidates are screened in blocks against the dictionary as it stands: adding atoms
        can only lower ``psi`` (projection onto a larger subspace), so a candidate with
        ``psi <= mu`` now would be rejected by the sequential algorithm too and is dropped
        exactly; the survivors are then tested one by one. The result is identical to the
        sample-by-sample loop of Algorithm 1.

        Args:
            candidates: ``(n, D)`` normalised state-action vectors.
            block: screening block size.
        """
        t0 = time.perf_counter()
        cc = self._check_candidates(candidates, "candidates")
        before = self._n
        for start in range(0, cc.shape[0], block):
            if self.full:
                break
            chunk = cc[start : start + block]
            keep = self._psi_batch(chunk) > self.mu
            for row in chunk[keep]:
                if self.full:
                    break
                self._consider_one(row)
        return ALDStats(
            candidates=int(cc.shape[0]),
            added=self._n - before,
            size=self._n,
            full=self.full,
            seconds=time.perf_counter() - t0,
        )

    def refresh_inverse(self) -> None:
        """Recompute ``(K + jitter I)^-1`` from scratch (Cholesky); optional re-conditioning."""
        if self._n == 0:
            return
        k = self.kernel_matrix()
        chol = np.linalg.cholesky(k)
        eye = np.eye(self._n)
        linv = np.linalg.solve(chol, eye)
        self._kinv[: self._n, : self._n] = linv.T @ linv
        self.version += 1

    # ------------------------------------------------------------------ features
    def features(self, c: np.ndarray) -> np.ndarray:
        """Feature vectors ``phi(c) = [k(c, c_{l_1}), ..., k(c, c_{l_d})]``, Eqs. (6)-(7).

        Args:
            c: ``(D,)`` or ``(n, D)`` normalised state-action vectors.

        Returns:
            ``(d,)`` or ``(n, d)`` float64 features.

        Raises:
            ValueError: empty dictionary, wrong shape, NaN/inf.
        """
        if self._n == 0:
            raise ValueError("dictionary: is empty; build it (ALD) before computing features")
        arr = as_float_array(c, "c", trailing=(self.dim,), ndim=(1, 2))
        out = gaussian_kernel(arr.reshape(-1, self.dim), self.atoms, self.sigma)
        return out[0] if arr.ndim == 1 else out

    def atoms_torch(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """Cached torch copy of the atoms (refreshed after every insertion)."""
        t = self._torch_cache.get(dtype)
        if t is None:
            t = torch.as_tensor(self.atoms, dtype=dtype).clone()
            self._torch_cache[dtype] = t
        return t

    def features_torch(self, c: torch.Tensor) -> torch.Tensor:
        """Torch feature map of Eqs. (6)-(7), differentiable w.r.t. ``c`` (hence the action).

        Args:
            c: ``(n, D)`` tensor.
        """
        if self._n == 0:
            raise ValueError("dictionary: is empty; build it (ALD) before computing features")
        if c.ndim != 2 or c.shape[-1] != self.dim:
            raise ValueError(f"c: expected shape (n, {self.dim}), got {tuple(c.shape)}")
        return gaussian_kernel_torch(c, self.atoms_torch(c.dtype), self.sigma)

    # ------------------------------------------------------------------ state
    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"atoms": self.atoms.copy(), "kernel_inverse": self.kernel_inverse.copy()}

    def load_state_arrays(self, atoms: np.ndarray, kernel_inverse: np.ndarray) -> None:
        atoms = np.asarray(atoms, dtype=np.float64)
        kinv = np.asarray(kernel_inverse, dtype=np.float64)
        n = atoms.shape[0]
        if atoms.ndim != 2 or (n and atoms.shape[1] != self.dim) or kinv.shape != (n, n):
            raise ValueError(
                f"dictionary: inconsistent state (atoms {atoms.shape}, inverse {kinv.shape}, dim {self.dim})"
            )
        cap = max(n, 1)
        self._atoms = np.zeros((cap, self.dim))
        self._kinv = np.zeros((cap, cap))
        self._atoms[:n] = atoms
        self._kinv[:n, :n] = kinv
        self._n = n
        self._torch_cache.clear()
        self.version += 1
