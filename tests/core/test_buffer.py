"""Replay buffer: ring semantics, terminated vs truncated, seeded sampling, persistence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from klsac_core.buffer import ReplayBuffer
from klsac_core.errors import CheckpointError


def _fill(buf: ReplayBuffer, n: int, start: int = 0) -> None:
    for i in range(start, start + n):
        buf.add(np.full(3, i), np.full(2, 0.01 * i), float(i), np.full(3, i + 1), i % 5 == 0, i % 7 == 0)


def test_ring_buffer_overwrites_oldest() -> None:
    buf = ReplayBuffer(3, 2, capacity=10)
    _fill(buf, 25)
    assert len(buf) == 10 and buf.total_added == 25
    idx = buf.ordered_indices()
    np.testing.assert_array_equal(buf.reward[idx], np.arange(15, 25))
    np.testing.assert_array_equal(buf.reward[buf.indices_since(22)], [22, 23, 24])
    # terminated and truncated are stored apart
    np.testing.assert_array_equal(buf.terminated[idx], np.arange(15, 25) % 5 == 0)
    np.testing.assert_array_equal(buf.truncated[idx], np.arange(15, 25) % 7 == 0)


def test_sampling_uses_the_given_generator() -> None:
    buf = ReplayBuffer(3, 2, capacity=100)
    _fill(buf, 50)
    b1 = buf.sample(16, np.random.default_rng(7))
    b2 = buf.sample(16, np.random.default_rng(7))
    np.testing.assert_array_equal(b1.reward, b2.reward)
    np.testing.assert_array_equal(b1.next_obs[:, 0], b1.reward + 1)  # rows stay aligned
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2, 5).sample(2, np.random.default_rng(0))


def test_save_load_round_trip(tmp_path: Path) -> None:
    buf = ReplayBuffer(3, 2, capacity=10)
    _fill(buf, 13)
    buf.save(tmp_path / "b.safetensors")
    back = ReplayBuffer.load(tmp_path / "b.safetensors")
    assert len(back) == 10 and back.total_added == 13
    for key in ReplayBuffer._KEYS:
        np.testing.assert_array_equal(getattr(back, key), getattr(buf, key))
    _fill(buf, 3, start=13)
    _fill(back, 3, start=13)
    np.testing.assert_array_equal(back.reward, buf.reward)


def test_corrupted_or_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not found"):
        ReplayBuffer.load(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all")
    with pytest.raises(CheckpointError, match="cannot read"):
        ReplayBuffer.load(bad)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"obs": np.zeros(4)}, "obs"),
        ({"action": np.array([0.0, np.nan])}, "action"),
        ({"reward": float("inf")}, "reward"),
        ({"next_obs": np.array([0.0, 1.0, np.inf])}, "next_obs"),
    ],
)
def test_bad_transitions(kwargs: dict, match: str) -> None:
    args = {"obs": np.zeros(3), "action": np.zeros(2), "reward": 0.0, "next_obs": np.zeros(3),
            "terminated": False, "truncated": False}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ReplayBuffer(3, 2, 5).add(**args)


def _episodes_stream(rng: np.random.Generator) -> list[tuple]:
    """Transitions in the order they are added, as ``(episode, obs, action, reward, next_obs,
    terminated, truncated)``: episodes of 1-6 steps ending in termination, truncation, or
    cut off without a flag (an interleaved source: the next obs does not continue it)."""
    out: list[tuple] = []
    for ep in range(30):
        length, end = int(rng.integers(1, 7)), int(rng.integers(0, 3))  # 0 term, 1 trunc, 2 cut
        obs = rng.normal(size=3)
        for t in range(length):
            nxt = rng.normal(size=3)
            last = t == length - 1
            out.append((ep, obs, rng.normal(size=2), float(rng.normal()), nxt, last and end == 0, last and end == 1))
            obs = nxt
    return out


@pytest.mark.parametrize("n", [1, 2, 4, 10])
def test_n_step_rows_equal_a_walk_over_the_episodes(n: int) -> None:
    """Against a walk over the added stream (episode ids known, not inferred), including
    overwritten slots, the newest transition and episodes cut without a flag."""
    rng = np.random.default_rng(11)
    stream = _episodes_stream(rng)
    gamma, cap = 0.8, 40
    buf = ReplayBuffer(3, 2, capacity=cap)
    for _, *tr in stream:
        buf.add(*tr)
    first = len(stream) - cap  # stream position of the oldest stored transition
    idx = buf.ordered_indices()
    got = buf.n_step(idx, n, gamma)
    for row, p in enumerate(range(first, len(stream))):
        ep, _, _, r, nxt, te, tr = stream[p]
        ret, m, q = r, 1, p
        while m < n and not (stream[q][5] or stream[q][6]) and q + 1 < len(stream) and stream[q + 1][0] == ep:
            q += 1
            ret += gamma ** m * stream[q][3]
            m += 1
        assert got.steps is not None and got.steps[row] == m
        assert got.reward[row] == pytest.approx(ret, rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(got.next_obs[row], stream[q][4])
        assert bool(got.terminated[row]) == stream[q][5] and bool(got.truncated[row]) == stream[q][6]
        np.testing.assert_array_equal(got.obs[row], stream[p][1])
        np.testing.assert_array_equal(got.action[row], stream[p][2])
    one = buf.get(idx)
    if n == 1:
        for f in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(got, f), getattr(one, f))
