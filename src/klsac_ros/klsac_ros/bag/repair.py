"""Salvage what is readable from a damaged or unfinalised bag, and rewrite it as a valid bag.

A recorder killed with SIGKILL (or a power cut) leaves an MCAP file with no summary, no
footer and no ``metadata.yaml``, possibly ending in a half-written chunk; rosbags cannot
open that. :func:`scan_mcap` walks the file record by record with the ``mcap`` library's
record parsers, keeps every chunk whose CRC checks, skips damaged chunks, and stops at a
truncated record. :func:`repair` writes the salvaged schemas, channels and messages into a
new, finalised bag (like ``ros2 bag reindex``, but also for truncated files). sqlite3 bags
are salvaged from their committed rows.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagCorruptError, BagNotFoundError
from .storage import BagWriter
from .typesupport import TypeRegistry

__all__ = [
    "SalvagedTopic",
    "Salvage",
    "find_storage_file",
    "scan_mcap",
    "scan_sqlite3",
    "salvage",
    "repair",
    "salvage_report",
    "dump_report",
]

MAGIC = b"\x89MCAP0\r\n"
_KNOWN_OPCODES = {int(op) for op in Opcode}


@dataclass
class SalvagedTopic:
    """A topic found in a damaged bag."""

    name: str
    msgtype: str
    msgdef: str
    type_hash: str
    offered_qos: list[Qos] = field(default_factory=list)
    count: int = 0


@dataclass
class Salvage:
    """What a scan found: topics, messages (``(topic, log_ns, publish_ns, data)``), problems.

    ``messages`` is filled as :meth:`iter_messages` runs (or at once by :func:`salvage`).
    """

    path: Path
    storage: str
    topics: dict[str, SalvagedTopic] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    chunks_ok: int = 0
    chunks_lost: int = 0
    complete: bool = False
    messages: list[tuple[str, int, int, bytes]] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


def find_storage_file(bag: str | Path) -> Path:
    """The ``.mcap`` / ``.db3`` file of a bag folder (or the file itself).

    Raises:
        BagNotFoundError: nothing there, or no storage file in the folder.
    """
    path = Path(bag)
    if not path.exists():
        raise BagNotFoundError(f"bag {path} does not exist")
    if path.is_file():
        return path
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
    if not files:
        raise BagNotFoundError(f"bag folder {path} holds no .mcap or .db3 file")
    return files[0]


def _channel_topic(channel: Channel, schema: Schema | None) -> SalvagedTopic:
    meta = channel.metadata or {}
    qos: list[Qos] = []
    if meta.get("offered_qos_profiles"):
        try:
            qos = parse_qos(meta["offered_qos_profiles"])
        except Exception:  # a damaged QoS string only loses the QoS
            qos = []
    msgtype = schema.name if schema is not None else ""
    msgdef = schema.data.decode(errors="replace") if schema is not None else ""
    return SalvagedTopic(
        name=channel.topic,
        msgtype=msgtype,
        msgdef=msgdef,
        type_hash=meta.get("topic_type_hash", ""),
        offered_qos=qos,
    )


def _read_exact(stream: BinaryIO, size: int) -> bytes | None:
    data = stream.read(size)
    return data if len(data) == size else None


def scan_mcap(path: Path, result: Salvage) -> Iterator[tuple[str, int, int, bytes]]:
    """Yield ``(topic, log_ns, publish_ns, data)`` of every readable message of an MCAP file.

    Fills ``result.topics``/``problems``/``chunks_*``/``complete`` as it goes; never raises
    for damage (it is reported in ``result.problems``).
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    by_channel: dict[int, SalvagedTopic] = {}

    def handle(record: Any) -> Iterator[tuple[str, int, int, bytes]]:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            topic = by_channel.get(record.channel_id)
            if topic is None:
                channel = channels.get(record.channel_id)
                if channel is None:
                    result.problems.append(
                        f"message on unknown channel {record.channel_id} dropped"
                    )
                    return
                topic = _channel_topic(channel, schemas.get(channel.schema_id))
                topic = result.topics.setdefault(topic.name, topic)
                by_channel[record.channel_id] = topic
            topic.count += 1
            yield topic.name, record.log_time, record.publish_time, bytes(record.data)

    with path.open("rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            result.problems.append(f"{path.name}: not an MCAP file (bad magic)")
            return
        while True:
            offset = stream.tell()
            head = _read_exact(stream, 9)
            if head is None:
                result.problems.append(
                    f"{path.name}: file ends at byte {offset} without summary/footer "
                    "(recording was not finalised)"
                )
                return
            opcode, length = struct.unpack("<BQ", head)
            if opcode not in _KNOWN_OPCODES:
                result.problems.append(
                    f"{path.name}: unknown record opcode 0x{opcode:02x} at byte {offset}; "
                    "the rest of the file is unreadable"
                )
                return
            body = _read_exact(stream, length)
            if body is None:
                result.problems.append(
                    f"{path.name}: truncated record (opcode 0x{opcode:02x}, {length} bytes) "
                    f"at byte {offset}; the last partial chunk is lost"
                )
                return
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                result.complete = True
                return
            data = ReadDataStream(BytesIO(body))
            try:
                if opcode == Opcode.CHUNK:
                    records = breakup_chunk(Chunk.read(data), validate_crc=True)
                elif opcode == Opcode.SCHEMA:
                    records = [Schema.read(data)]
                elif opcode == Opcode.CHANNEL:
                    records = [Channel.read(data)]
                elif opcode == Opcode.MESSAGE:
                    records = [Message.read(data, length)]
                else:
                    records = []
            except Exception as err:  # CRC, decompression or field errors: skip the record
                if opcode == Opcode.CHUNK:
                    result.chunks_lost += 1
                result.problems.append(
                    f"{path.name}: damaged record (opcode 0x{opcode:02x}) at byte {offset} "
                    f"skipped: {err}"
                )
                continue
            if opcode == Opcode.CHUNK:
                result.chunks_ok += 1
            for record in records:
                yield from handle(record)


def _sqlite_rows(path: Path, result: Salvage) -> Iterator[tuple[str, int, int, bytes]]:
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as err:
        result.problems.append(f"{path.name}: cannot open sqlite3 database: {err}")
        return
    try:
        defs: dict[str, tuple[str, str]] = {}
        try:
            for ttype, text, thash in conn.execute(
                "SELECT topic_type, encoded_message_definition, type_description_hash "
                "FROM message_definitions"
            ):
                defs[ttype] = (text, thash)
        except sqlite3.Error:
            pass  # schema version < 4 has no definitions table
        ids: dict[int, SalvagedTopic] = {}
        for tid, name, ttype, qos_text in conn.execute(
            "SELECT id, name, type, offered_qos_profiles FROM topics"
        ):
            try:
                qos = parse_qos(qos_text) if qos_text else []
            except Exception:
                qos = []
            text, thash = defs.get(ttype, ("", ""))
            topic = SalvagedTopic(name, ttype, text, thash, qos)
            ids[tid] = result.topics.setdefault(name, topic)
        for tid, stamp, data in conn.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"
        ):
            row_topic = ids.get(tid)
            if row_topic is None:
                continue
            row_topic.count += 1
            yield row_topic.name, stamp, stamp, bytes(data)
        result.complete = bool(
            conn.execute("SELECT count(*) FROM metadata").fetchone()[0]
        ) if _has_table(conn, "metadata") else False
        if not result.complete:
            result.problems.append(f"{path.name}: no metadata row (recording was not finalised)")
    except sqlite3.Error as err:
        result.problems.append(f"{path.name}: sqlite3 error after the readable rows: {err}")
    finally:
        conn.close()


def _has_table(conn: sqlite3.Connection, name: str) -> bool:
    row = conn.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name=?", (name,))
    return row.fetchone() is not None


def scan_sqlite3(path: Path, result: Salvage) -> Iterator[tuple[str, int, int, bytes]]:
    """Yield the committed messages of a sqlite3 bag file (see :func:`scan_mcap`)."""
    yield from _sqlite_rows(path, result)


def salvage(bag: str | Path, *, keep_messages: bool = True) -> Salvage:
    """Scan a bag (folder or storage file) and collect everything readable.

    Args:
        bag: bag folder or ``.mcap``/``.db3`` file.
        keep_messages: keep the messages in ``result.messages`` (else only count them).

    Raises:
        BagNotFoundError: there is no storage file.
    """
    path = find_storage_file(bag)
    storage = "mcap" if path.suffix == ".mcap" else "sqlite3"
    result = Salvage(path=path, storage=storage)
    scan = scan_mcap if storage == "mcap" else scan_sqlite3
    for item in scan(path, result):
        if keep_messages:
            result.messages.append(item)
    return result


def _topic_definition(topic: SalvagedTopic, registry: TypeRegistry) -> tuple[str, str]:
    msgdef, type_hash = topic.msgdef, topic.type_hash
    if not msgdef or not type_hash:
        try:
            known_def, known_hash = registry.definition(topic.msgtype)
        except Exception:
            known_def, known_hash = "", ""
        msgdef = msgdef or known_def
        type_hash = type_hash or known_hash
    return msgdef, type_hash


def repair(
    bag: str | Path,
    out: str | Path | None = None,
    *,
    storage: str = "mcap",
    registry: TypeRegistry | None = None,
) -> Salvage:
    """Rewrite the readable part of ``bag`` into a new finalised bag at ``out``.

    Args:
        bag: damaged bag folder or storage file.
        out: new bag folder (default: ``<bag>_repaired`` beside it); must not exist.
        storage: storage of the new bag.
        registry: type registry to fill in missing definitions from.

    Returns:
        The salvage report (``messages`` left empty; counts in ``topics``).

    Raises:
        BagNotFoundError: there is no storage file.
        BagCorruptError: nothing at all could be read.
    """
    src = Path(bag)
    dst = Path(out) if out is not None else src.with_name(src.name.rstrip("/") + "_repaired")
    registry = registry or TypeRegistry()
    path = find_storage_file(src)
    result = Salvage(path=path, storage="mcap" if path.suffix == ".mcap" else "sqlite3")
    scan = scan_mcap if result.storage == "mcap" else scan_sqlite3
    writer: BagWriter | None = None
    ids: dict[str, int] = {}
    try:
        for topic_name, log_ns, pub_ns, data in scan(path, result):
            if writer is None:
                writer = BagWriter(
                    dst, storage=storage, custom_data={"repaired_from": str(path)}
                )
            if topic_name not in ids:
                topic = result.topics[topic_name]
                msgdef, type_hash = _topic_definition(topic, registry)
                ids[topic_name] = writer.add_topic(
                    topic.name, topic.msgtype, msgdef=msgdef, type_hash=type_hash,
                    offered_qos=topic.offered_qos,
                )
            writer.write(ids[topic_name], log_ns, data, pub_ns)
    finally:
        if writer is not None:
            writer.close()
    if writer is None:
        raise BagCorruptError(
            f"no readable message in {path}: " + "; ".join(result.problems or ["empty"]),
            readable=0,
        )
    return result


def salvage_report(result: Salvage) -> dict[str, Any]:
    """A JSON-able summary of a salvage."""
    return {
        "path": str(result.path),
        "storage": result.storage,
        "complete": result.complete,
        "message_count": result.message_count,
        "chunks_ok": result.chunks_ok,
        "chunks_lost": result.chunks_lost,
        "topics": {
            t.name: {"type": t.msgtype, "count": t.count} for t in result.topics.values()
        },
        "problems": list(result.problems),
    }


def dump_report(result: Salvage) -> str:
    """The salvage summary as YAML text."""
    return yaml.safe_dump(salvage_report(result), sort_keys=False)
