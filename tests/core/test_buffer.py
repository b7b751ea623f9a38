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
