"""klsac_core.eventlog against independent references: the published CRC-32C check value,
and TensorBoard's own event reader (``EventAccumulator``) for the written files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from klsac_core.eventlog import ScalarEventWriter, crc32c, masked_crc32c


def _read(path: Path) -> object:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def test_crc32c_check_values() -> None:
    assert crc32c(b"123456789") == 0xE3069283  # the CRC-32C check value (RFC 3720 B.4 family)
    assert crc32c(b"") == 0
    assert crc32c(bytes(32)) == 0x8A9136AA  # RFC 3720 B.4: 32 bytes of zeros
    assert crc32c(bytes([0xFF] * 32)) == 0x62A8AB43  # RFC 3720 B.4: 32 bytes of 0xff
    crc = crc32c(b"abc")
    assert masked_crc32c(b"abc") == ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF


def test_tensorboard_reads_back_every_finite_scalar(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    values = rng.normal(size=50) * 10.0 ** rng.integers(-3, 6, size=50)
    with ScalarEventWriter(tmp_path / "tb") as w:
        for step, v in enumerate(values):
            assert w.add(step * 7, {"a/loss": v, "b": step % 2 == 0, "skip_nan": float("nan"),
                                    "skip_none": None, "skip_inf": float("inf")}, wall_time=1000.0 + step) == 2
        assert w.add(999, {"only": float("nan")}) == 0
    acc = _read(w.path)
    assert set(acc.Tags()["scalars"]) == {"a/loss", "b"}  # type: ignore[attr-defined]
    loss = acc.Scalars("a/loss")  # type: ignore[attr-defined]
    assert [e.step for e in loss] == [7 * i for i in range(50)]
    assert [e.wall_time for e in loss] == [1000.0 + i for i in range(50)]
    np.testing.assert_array_equal([e.value for e in loss], values.astype(np.float32))  # simple_value is float32
    assert [e.value for e in acc.Scalars("b")] == [float(i % 2 == 0) for i in range(50)]  # type: ignore[attr-defined]


def test_a_truncated_last_record_loses_only_that_record(tmp_path: Path) -> None:
    with ScalarEventWriter(tmp_path) as w:
        for step in range(5):
            w.add(step, {"x": float(step)})
    data = w.path.read_bytes()
    w.path.write_bytes(data[:-7])  # a crash in the middle of the last record
    assert [e.step for e in _read(w.path).Scalars("x")] == [0, 1, 2, 3]  # type: ignore[attr-defined]


def test_record_framing_and_separate_files(tmp_path: Path) -> None:
    a, b = ScalarEventWriter(tmp_path), ScalarEventWriter(tmp_path)
    a.close()
    b.close()
    assert a.path != b.path and a.path.parent == b.path.parent == tmp_path
    data = a.path.read_bytes()  # the file_version record alone
    (n,) = struct.unpack("<Q", data[:8])
    assert len(data) == 8 + 4 + n + 4
    assert struct.unpack("<I", data[8:12])[0] == masked_crc32c(data[:8])
    assert struct.unpack("<I", data[12 + n:])[0] == masked_crc32c(data[12:12 + n])
    assert b"brain.Event:2" in data[12:12 + n]


def test_bad_input_names_the_field(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="logdir"):
        ScalarEventWriter(tmp_path / "file")
    with ScalarEventWriter(tmp_path / "ok") as w, pytest.raises(ValueError, match="scalars: empty tag"):
        w.add(0, {"": 1.0})
