"""rosbag2 bag writer (metadata version 9) with MCAP (default) or sqlite3 storage.

The layout is what ``ros2 bag record`` writes on Jazzy, so ``ros2 bag info/play``,
Foxglove and rosbags open the result:

- ``<bag>/metadata.yaml`` (version 9, written on close) and ``<bag>/<bag>_0.mcap``
  (or ``_0.db3``);
- MCAP: profile ``ros2``, one schema per type (encoding ``ros2msg``, the definition with
  its dependencies), one channel per topic (encoding ``cdr``, metadata
  ``offered_qos_profiles`` and ``topic_type_hash``), ``log_time`` = receive time,
  ``publish_time`` = send time, and a ``rosbag2`` metadata record with the serialized
  metadata, as ``rosbag2_storage_mcap`` writes;
- sqlite3: the rosbag2 schema version 4 tables.

Crash safety: the MCAP writer closes the open chunk and flushes the file every
``flush_period`` seconds (and whenever the chunk reaches ``chunk_size`` bytes); sqlite3
commits on the same schedule. A killed recorder therefore loses at most the last
``flush_period`` of data; ``repair`` turns what is on disk into a finalised bag.
"""

from __future__ import annotations

import io
import sqlite3
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9

from .errors import BagWriteError

__all__ = [
    "STORAGES",
    "COMPRESSIONS",
    "TopicRecord",
    "BagWriter",
    "metadata_dict",
    "write_metadata_yaml",
]

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = "klsac_ros.bag (mcap python writer)"


@dataclass
class TopicRecord:
    """One recorded topic (a rosbag2 'connection')."""

    id: int
    name: str
    msgtype: str
    msgdef: str
    type_hash: str
    offered_qos: list[Qos] = field(default_factory=list)
    serialization_format: str = "cdr"
    count: int = 0

    def qos_yaml(self) -> str:
        """``offered_qos_profiles`` as the YAML string MCAP channels and sqlite3 store."""
        return yaml.safe_dump(dump_qos_v9(self.offered_qos), default_flow_style=False).strip()


def metadata_dict(
    *,
    storage: str,
    files: Sequence[str],
    topics: Sequence[TopicRecord],
    start_ns: int,
    end_ns: int,
    compression: str = "",
    custom_data: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a version-9 ``metadata.yaml``."""
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": storage,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": dump_qos_v9(t.offered_qos),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": compression,
        "compression_mode": "",
        "relative_file_paths": list(files),
        "files": [
            {
                "path": f,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
            for f in files
        ],
        "custom_data": custom_data or {},
        "ros_distro": ROS_DISTRO,
    }


def _dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


class _McapStorage:
    def __init__(self, path: Path, compression: str, chunk_size: int) -> None:
        self.path = path
        self.stream = path.open("xb")
        self.writer = McapWriter(
            self.stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression]
        )
        self.writer.start(profile="ros2", library=LIBRARY)
        self.schema_ids: dict[str, int] = {}

    def add_topic(self, topic: TopicRecord) -> int:
        if topic.msgtype not in self.schema_ids:
            self.schema_ids[topic.msgtype] = self.writer.register_schema(
                name=topic.msgtype, encoding="ros2msg", data=topic.msgdef.encode()
            )
        return self.writer.register_channel(
            topic=topic.name,
            message_encoding=topic.serialization_format,
            schema_id=self.schema_ids[topic.msgtype],
            metadata={
                "offered_qos_profiles": topic.qos_yaml(),
                "topic_type_hash": topic.type_hash,
            },
        )

    def write(self, channel: int, log_ns: int, data: bytes, pub_ns: int, seq: int) -> None:
        self.writer.add_message(
            channel_id=channel, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq
        )

    def flush(self) -> None:
        self.writer.flush()

    def close(self, metadata_text: str) -> None:
        self.writer.add_metadata(
            "rosbag2", {"serialized_metadata": metadata_text, "ROS_DISTRO": ROS_DISTRO}
        )
        self.writer.finish()
        self.stream.close()

    def abort(self) -> None:
        self.stream.close()


class _Sqlite3Storage:
    SCHEMA = """
    CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
    CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                          metadata TEXT NOT NULL);
    CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                        serialization_format TEXT NOT NULL,
                        offered_qos_profiles TEXT NOT NULL,
                        type_description_hash TEXT NOT NULL);
    CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                     encoding TEXT NOT NULL,
                                     encoded_message_definition TEXT NOT NULL,
                                     type_description_hash TEXT NOT NULL);
    CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                          timestamp INTEGER NOT NULL, data BLOB NOT NULL);
    CREATE INDEX timestamp_idx ON messages (timestamp ASC);
    """

    def __init__(self, path: Path) -> None:
        if path.exists():
            raise BagWriteError(f"{path} exists already")
        self.path = path
        self.conn = sqlite3.connect(str(path))
        self.conn.executescript(self.SCHEMA)
        self.conn.execute("INSERT INTO schema VALUES (4, ?)", (ROS_DISTRO,))
        self.conn.commit()
        self.types: set[str] = set()

    def add_topic(self, topic: TopicRecord) -> int:
        if topic.msgtype not in self.types:
            self.types.add(topic.msgtype)
            self.conn.execute(
                "INSERT INTO message_definitions (topic_type, encoding, "
                "encoded_message_definition, type_description_hash) VALUES (?, ?, ?, ?)",
                (topic.msgtype, "ros2msg", topic.msgdef, topic.type_hash),
            )
        self.conn.execute(
            "INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)",
            (topic.id, topic.name, topic.msgtype, topic.serialization_format,
             topic.qos_yaml(), topic.type_hash),
        )
        return topic.id

    def write(self, channel: int, log_ns: int, data: bytes, pub_ns: int, seq: int) -> None:
        del pub_ns, seq  # the sqlite3 schema keeps only the receive time
        self.conn.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
            (channel, log_ns, data),
        )

    def flush(self) -> None:
        self.conn.commit()

    def close(self, metadata_text: str) -> None:
        self.conn.execute(
            "INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
            (METADATA_VERSION, metadata_text),
        )
        self.conn.commit()
        self.conn.close()

    def abort(self) -> None:
        self.conn.close()


class BagWriter:
    """Write a rosbag2 bag from serialized (CDR) messages.

    Args:
        path: bag folder to create (must not exist).
        storage: ``"mcap"`` or ``"sqlite3"``.
        compression: MCAP chunk compression, ``"none"``, ``"zstd"`` or ``"lz4"``.
        chunk_size: MCAP chunk size in bytes before a chunk is closed.
        flush_period: seconds between forced chunk closes / commits (crash-loss bound).
        custom_data: ``custom_data`` of ``metadata.yaml``.

    Raises:
        BagWriteError: the path exists or the options are invalid.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: str = "mcap",
        compression: str = "none",
        chunk_size: int = 768 * 1024,
        flush_period: float = 1.0,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagWriteError(f"unknown storage {storage!r}; expected one of {STORAGES}")
        if compression not in COMPRESSIONS:
            raise BagWriteError(f"unknown compression {compression!r}; expected {list(COMPRESSIONS)}")
        if storage == "sqlite3" and compression != "none":
            raise BagWriteError("sqlite3 storage has no chunk compression")
        if self.path.exists():
            raise BagWriteError(f"{self.path} exists already, not overwriting")
        try:
            self.path.mkdir(parents=True)
        except OSError as err:
            raise BagWriteError(f"cannot create bag folder {self.path}: {err}") from err
        self.storage_id = storage
        self.compression = compression
        self.flush_period = flush_period
        self.custom_data = dict(custom_data or {})
        ext = "mcap" if storage == "mcap" else "db3"
        self.file_name = f"{self.path.name}_0.{ext}"
        file_path = self.path / self.file_name
        self._storage: _McapStorage | _Sqlite3Storage
        if storage == "mcap":
            self._storage = _McapStorage(file_path, compression, chunk_size)
        else:
            self._storage = _Sqlite3Storage(file_path)
        self.topics: dict[str, TopicRecord] = {}
        self._by_channel: dict[int, TopicRecord] = {}
        self.start_ns = 2**63 - 1
        self.end_ns = 0
        self._last_flush = time.monotonic()
        self.closed = False

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        msgdef: str,
        type_hash: str,
        offered_qos: Sequence[Qos] = (),
        serialization_format: str = "cdr",
    ) -> int:
        """Register a topic; returns the id to :meth:`write` with.

        Raises:
            BagWriteError: the topic is registered already, or the bag is closed.
        """
        if self.closed:
            raise BagWriteError(f"bag {self.path} is closed")
        if name in self.topics:
            raise BagWriteError(f"topic {name} is registered already")
        record = TopicRecord(
            id=len(self.topics) + 1,
            name=name,
            msgtype=msgtype,
            msgdef=msgdef,
            type_hash=type_hash,
            offered_qos=list(offered_qos),
            serialization_format=serialization_format,
        )
        record.id = self._storage.add_topic(record)
        self.topics[name] = record
        self._by_channel[record.id] = record
        return record.id

    def write(
        self, topic_id: int, log_ns: int, data: bytes, publish_ns: int | None = None, sequence: int = 0
    ) -> None:
        """Store one serialized message received at ``log_ns`` (nanoseconds since the epoch)."""
        if self.closed:
            raise BagWriteError(f"bag {self.path} is closed")
        record = self._by_channel[topic_id]
        self._storage.write(
            topic_id, log_ns, bytes(data), log_ns if publish_ns is None else publish_ns,
            sequence & 0xFFFFFFFF,
        )
        record.count += 1
        self.start_ns = min(self.start_ns, log_ns)
        self.end_ns = max(self.end_ns, log_ns)
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Flush if ``flush_period`` has passed since the last flush."""
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the open MCAP chunk (or commit) and flush the file to the OS."""
        if not self.closed:
            self._storage.flush()
        self._last_flush = time.monotonic()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` of what has been written so far."""
        return metadata_dict(
            storage=self.storage_id,
            files=[self.file_name],
            topics=list(self.topics.values()),
            start_ns=self.start_ns,
            end_ns=self.end_ns,
            compression="",
            custom_data=self.custom_data,
        )

    def close(self) -> None:
        """Finalise the storage file and write ``metadata.yaml`` (idempotent)."""
        if self.closed:
            return
        info = self.metadata()
        try:
            self._storage.close(_dump_yaml(info))
        finally:
            self.closed = True
        write_metadata_yaml(self.path, info)


def write_metadata_yaml(bag: Path, info: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (temporary file, then rename)."""
    text = io.StringIO()
    text.write(_dump_yaml({"rosbag2_bagfile_information": info}))
    tmp = bag / "metadata.yaml.tmp"
    tmp.write_text(text.getvalue())
    tmp.replace(bag / "metadata.yaml")
