"""TensorBoard-readable scalar event files, written without TensorBoard or TensorFlow.

An event file is a TFRecord stream (``uint64 length``, ``uint32 masked-CRC32C(length)``,
``data``, ``uint32 masked-CRC32C(data)``, little-endian) of ``tensorflow.Event`` protocol
buffers: the first carries ``file_version = "brain.Event:2"``, each later one a
``Summary`` with ``simple_value`` scalars. Only the few protobuf fields needed are encoded
here (``Event``: 1 wall_time double, 2 step int64, 3 file_version string, 5 summary;
``Summary``: 1 value; ``Summary.Value``: 1 tag string, 2 simple_value float), which is what
``tensorboard``'s ``EventAccumulator`` reads as scalars (``tests/core/test_eventlog.py``
reads the files back with it).

The file is an append-only stream, flushed after every :meth:`ScalarEventWriter.add`
call group, as TensorBoard itself writes them: a crash leaves at most a truncated last
record, which readers detect by its CRC and skip. A resumed run opens a new file in the
same directory; TensorBoard merges them.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

__all__ = ["ScalarEventWriter", "crc32c", "masked_crc32c"]


def _crc32c_table() -> list[int]:
    poly = 0x82F63B78  # Castagnoli, reflected
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ poly if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of ``data``, as TFRecord uses."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """TFRecord's masked CRC: ``((crc >> 15) | (crc << 17)) + 0xa282ead8`` mod 2^32."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(value: int) -> bytes:
    if value < 0:
        value += 1 << 64  # int64 two's complement, as protobuf encodes negative int64
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _varint((field << 3) | 2) + _varint(len(payload)) + payload


def _event(wall_time: float, step: int, *, file_version: str | None = None, summary: bytes | None = None) -> bytes:
    msg = b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(int(step))
    if file_version is not None:
        msg += _length_delimited(3, file_version.encode("utf-8"))
    if summary is not None:
        msg += _length_delimited(5, summary)
    return msg


def _summary(scalars: Mapping[str, float]) -> bytes:
    out = b""
    for tag, value in scalars.items():
        v = _length_delimited(1, tag.encode("utf-8")) + b"\x15" + struct.pack("<f", float(value))
        out += _length_delimited(1, v)
    return out


class ScalarEventWriter:
    """Appends scalar summaries to one new ``events.out.tfevents.*`` file in ``logdir``.

    Args:
        logdir: directory (created); the file name carries time, host and pid, so two
            writers (or a resumed run) never share a file.

    Raises:
        ValueError: ``logdir`` exists and is not a directory.
    """

    def __init__(self, logdir: str | Path) -> None:
        logdir = Path(logdir)
        if logdir.exists() and not logdir.is_dir():
            raise ValueError(f"logdir: {logdir} exists and is not a directory")
        logdir.mkdir(parents=True, exist_ok=True)
        now = time.time()
        name = f"events.out.tfevents.{int(now)}.{socket.gethostname()}.{os.getpid()}.{id(self)}"
        self.path = logdir / name
        self._file = open(self.path, "ab")  # noqa: SIM115 - closed by close()
        self._write(_event(now, 0, file_version="brain.Event:2"))
        self._file.flush()

    def _write(self, data: bytes) -> None:
        header = struct.pack("<Q", len(data))
        self._file.write(header + struct.pack("<I", masked_crc32c(header)) + data
                         + struct.pack("<I", masked_crc32c(data)))

    def add(self, step: int, scalars: Mapping[str, float | int | bool | None],
            wall_time: float | None = None) -> int:
        """One event at ``step`` with every finite value of ``scalars`` (``None``, NaN and
        inf are left out: TensorBoard has no use for them). Returns the number written.

        Raises:
            ValueError: an empty tag.
        """
        clean: dict[str, float] = {}
        for tag, value in scalars.items():
            if not tag:
                raise ValueError("scalars: empty tag")
            if value is None:
                continue
            v = float(value)
            if math.isfinite(v):
                clean[tag] = v
        if clean:
            self._write(_event(time.time() if wall_time is None else wall_time, step, summary=_summary(clean)))
            self._file.flush()
        return len(clean)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> ScalarEventWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
