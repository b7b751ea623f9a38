"""FIFO replay buffer with termination and time-limit truncation stored apart."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from .errors import CheckpointError
from .validation import as_float_array, check_finite_scalar

__all__ = ["Batch", "ReplayBuffer"]


@dataclass(frozen=True)
class Batch:
    """A sampled batch (float64 arrays; ``terminated``/``truncated`` are bool)."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    steps: np.ndarray | None = None  # n-step rows (ReplayBuffer.n_step): steps m per row; None = 1

    def __len__(self) -> int:
        return int(self.reward.shape[0])


class ReplayBuffer:
    """Ring buffer of ``(s, a, r, s', terminated, truncated)``.

    ``terminated`` (a true terminal state: no bootstrap) and ``truncated`` (time limit: the
    next state still has a value) are kept apart; only ``terminated`` masks the bootstrap.

    Args:
        obs_dim: observation dimension.
        act_dim: action dimension.
        capacity: maximum number of transitions.
    """

    _KEYS = ("obs", "action", "reward", "next_obs", "terminated", "truncated")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: must be >= 1, got {capacity}")
        self.obs_dim, self.act_dim, self.capacity = int(obs_dim), int(act_dim), int(capacity)
        self.obs = np.zeros((capacity, obs_dim))
        self.action = np.zeros((capacity, act_dim))
        self.reward = np.zeros(capacity)
        self.next_obs = np.zeros((capacity, obs_dim))
        self.terminated = np.zeros(capacity, dtype=bool)
        self.truncated = np.zeros(capacity, dtype=bool)
        self._size = 0
        self._ptr = 0
        self.total_added = 0

    def __len__(self) -> int:
        return self._size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
            terminated: bool, truncated: bool) -> None:
        """Store one transition (validated: shapes and finiteness).

        Raises:
            ValueError: wrong shape or NaN/inf in any field.
        """
        o = as_float_array(obs, "obs", trailing=(self.obs_dim,), ndim=(1,))
        a = as_float_array(action, "action", trailing=(self.act_dim,), ndim=(1,))
        r = check_finite_scalar(reward, "reward")
        o2 = as_float_array(next_obs, "next_obs", trailing=(self.obs_dim,), ndim=(1,))
        i = self._ptr
        self.obs[i], self.action[i], self.reward[i], self.next_obs[i] = o, a, r, o2
        self.terminated[i], self.truncated[i] = bool(terminated), bool(truncated)
        self._ptr = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self.total_added += 1

    def indices_since(self, total_mark: int) -> np.ndarray:
        """Storage indices of transitions added after ``total_added`` was ``total_mark``
        (oldest first; ones already overwritten are omitted)."""
        count = min(self.total_added - total_mark, self._size)
        if count <= 0:
            return np.zeros(0, dtype=np.int64)
        return (self._ptr - count + np.arange(count)) % self.capacity

    def ordered_indices(self) -> np.ndarray:
        """All storage indices, oldest first."""
        return self.indices_since(self.total_added - self._size)

    def get(self, idx: np.ndarray) -> Batch:
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx],
                     self.terminated[idx], self.truncated[idx])

    def n_step(self, idx: np.ndarray, n: int, gamma: float) -> Batch:
        """Uncorrected n-step rows from storage indices ``idx`` (``critic.n_step``).

        Row ``t`` follows its episode forward through the next storage slots while the
        transition neither terminated nor was truncated, the next slot holds the episode's
        next step (written after it, and its ``obs`` equals this ``next_obs``) and fewer
        than ``n`` steps are taken. It returns ``reward = sum_{k<m} gamma^k r_{t+k}`` (the
        stored, unscaled rewards), ``next_obs`` / ``terminated`` / ``truncated`` of the
        ``m``-th transition and ``steps = m``. ``n = 1`` gives :meth:`get` with ``steps`` 1.
        """
        idx = np.asarray(idx, dtype=np.int64)
        cur = idx.copy()
        reward = self.reward[idx].astype(np.float64).copy()
        steps = np.ones(idx.shape[0], dtype=np.int64)
        newest = (self._ptr - 1) % self.capacity
        alive = ~self.terminated[cur] & ~self.truncated[cur]
        for k in range(1, n):
            nxt = (cur + 1) % self.capacity
            cont = alive & (cur != newest)
            if cont.any():
                rows = np.flatnonzero(cont)
                same = np.all(self.next_obs[cur[rows]] == self.obs[nxt[rows]], axis=1)
                cont[rows[~same]] = False
            if not cont.any():
                break
            cur[cont] = nxt[cont]
            reward[cont] += gamma ** k * self.reward[cur[cont]]
            steps[cont] += 1
            alive = cont & ~self.terminated[cur] & ~self.truncated[cur]
        return Batch(self.obs[idx], self.action[idx], reward, self.next_obs[cur],
                     self.terminated[cur], self.truncated[cur], steps)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Uniform sample with replacement drawn from the explicit ``rng``.

        Raises:
            ValueError: the buffer is empty.
        """
        if self._size == 0:
            raise ValueError("buffer: cannot sample from an empty replay buffer")
        return self.get(rng.integers(0, self._size, size=batch_size))

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Contents in storage order plus the ring pointer (for safetensors)."""
        n = self._size
        out = {k: np.ascontiguousarray(getattr(self, k)[:n]) for k in self._KEYS}
        out["terminated"] = out["terminated"].astype(np.uint8)
        out["truncated"] = out["truncated"].astype(np.uint8)
        out["meta"] = np.array([self._ptr, self._size, self.total_added, self.capacity], dtype=np.int64)
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        try:
            ptr, size, total, capacity = (int(v) for v in arrays["meta"])
            if capacity != self.capacity or size > capacity:
                raise CheckpointError(f"buffer: capacity {capacity} in file, {self.capacity} configured")
            for k in self._KEYS:
                v = arrays[k]
                if v.shape[0] != size:
                    raise CheckpointError(f"buffer: field {k!r} has {v.shape[0]} rows, expected {size}")
                getattr(self, k)[:size] = v.astype(getattr(self, k).dtype)
        except KeyError as err:
            raise CheckpointError(f"buffer: missing array {err}") from err
        self._ptr, self._size, self.total_added = ptr, size, total

    def save(self, path: str | Path) -> None:
        """Write the buffer to a safetensors file."""
        save_file(self.state_arrays(), str(path))

    @classmethod
    def load(cls, path: str | Path) -> ReplayBuffer:
        """Read a buffer written by :meth:`save` (no pickle)."""
        try:
            arrays = load_file(str(path))
        except FileNotFoundError as err:
            raise CheckpointError(f"buffer: file not found: {path}") from err
        except Exception as err:  # safetensors raises its own error types on corruption
            raise CheckpointError(f"buffer: cannot read {path}: {err}") from err
        if "meta" not in arrays or "obs" not in arrays or "action" not in arrays:
            raise CheckpointError(f"buffer: {path} lacks required arrays")
        buf = cls(arrays["obs"].shape[1], arrays["action"].shape[1], int(arrays["meta"][3]))
        buf.load_state_arrays(arrays)
        return buf
