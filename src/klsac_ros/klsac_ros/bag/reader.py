"""Read rosbag2 bags (MCAP or sqlite3) with rosbags, with errors that name the problem.

Messages are decoded with rclpy's own deserializer when the message package is importable
(the same code the nodes use), else with the definition embedded in the bag (rosbags), so
a bag with custom types is readable without their package being built.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from rclpy.serialization import deserialize_message
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.typesys.msg import get_types_from_msg

from .errors import BagCorruptError, BagNotFoundError, MissingTopicError, UnknownMessageTypeError
from .typesupport import TypeRegistry, message_class

__all__ = ["BagMessage", "TopicInfo", "BagReader", "REPAIR_HINT"]

REPAIR_HINT = "try `python -m klsac_ros.bag repair {bag}` to rewrite its readable part"


class BagMessage(NamedTuple):
    """One stored message: topic, type, receive time (ns since epoch), CDR bytes."""

    topic: str
    msgtype: str
    log_ns: int
    data: bytes


@dataclass
class TopicInfo:
    """A topic of a bag: type, message count, type hash, offered QoS."""

    name: str
    msgtype: str
    count: int
    type_hash: str = ""
    offered_qos: list[Qos] = field(default_factory=list)
    msgdef: str = ""


class BagReader:
    """Open a bag folder (or a single ``.mcap``/``.db3`` file) for reading.

    Args:
        path: the bag.

    Raises:
        BagNotFoundError: nothing at ``path``.
        BagCorruptError: the bag cannot be opened (e.g. unfinalised); the message names why
            and how to repair it.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagNotFoundError(f"bag {self.path} does not exist")
        if self.path.is_dir() and not (self.path / "metadata.yaml").exists():
            raise BagCorruptError(
                f"bag {self.path} has no metadata.yaml (recording not finalised?)",
                hint=REPAIR_HINT.format(bag=self.path),
            )
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, KeyError, ValueError, OSError) as err:
            raise BagCorruptError(
                f"cannot open bag {self.path}: {err}", hint=REPAIR_HINT.format(bag=self.path)
            ) from err
        self._registry: TypeRegistry | None = None
        self._classes: dict[str, Any] = {}
        self._registered: set[str] = set()
        self.topics: dict[str, TopicInfo] = {}
        self._conns: dict[str, list[Connection]] = {}
        for conn in self._reader.connections:
            info = self.topics.get(conn.topic)
            qos = list(getattr(conn.ext, "offered_qos_profiles", []) or [])
            if info is None:
                self.topics[conn.topic] = TopicInfo(
                    conn.topic, conn.msgtype, conn.msgcount, conn.digest or "", qos,
                    conn.msgdef.data if conn.msgdef else "",
                )
            else:
                info.count += conn.msgcount
            self._conns.setdefault(conn.topic, []).append(conn)

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        self._reader.close()

    @property
    def start_ns(self) -> int:
        return int(self._reader.start_time) if self.message_count else 0

    @property
    def end_ns(self) -> int:
        """Time of the last message (inclusive)."""
        return max(self.start_ns, int(self._reader.end_time) - 1) if self.message_count else 0

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def message_count(self) -> int:
        return int(self._reader.message_count)

    @property
    def storage(self) -> str:
        if self.path.is_file():
            return "sqlite3" if self.path.suffix == ".db3" else "mcap"
        return "sqlite3" if any(self.path.glob("*.db3")) else "mcap"

    def require(self, topics: Iterable[str]) -> None:
        """Raise :class:`MissingTopicError` naming every topic of ``topics`` not in the bag."""
        missing = [t for t in topics if t not in self.topics]
        if missing:
            raise MissingTopicError(
                f"bag {self.path} lacks topic(s) {', '.join(missing)}; it has: "
                + ", ".join(sorted(self.topics))
            )

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in receive-time order (optionally of some topics, in ``[start, stop)``).

        Raises:
            BagCorruptError: the storage is damaged part-way (``readable`` = how many were
                read before).
        """
        wanted = None if topics is None else set(topics)
        conns = [
            c for c in self._reader.connections if wanted is None or c.topic in wanted
        ]
        if not conns:
            return
        count = 0
        try:
            for conn, stamp, data in self._reader.messages(
                connections=conns, start=start_ns, stop=stop_ns
            ):
                count += 1
                yield BagMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
        except (ReaderError, OSError, ValueError, KeyError, IndexError) as err:
            raise BagCorruptError(
                f"bag {self.path} is damaged after {count} readable message(s): {err}",
                readable=count,
                hint=REPAIR_HINT.format(bag=self.path),
            ) from err

    def decode(self, msg: BagMessage) -> Any:
        """Deserialize a message.

        With the definition embedded in the bag (rosbags), i.e. exactly the layout that was
        recorded, even if the local package has changed or is not built; else (or if that
        fails, e.g. a writer that padded the CDR) with the local rclpy class.

        Raises:
            UnknownMessageTypeError: neither works (the message names the type).
        """
        embedded_error: Exception | None = None
        try:
            store = self._store_for(msg.topic, msg.msgtype)
            return store.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as err:  # fall back to rclpy below
            embedded_error = err
        cls = self._classes.get(msg.msgtype)
        if cls is None:
            try:
                cls = message_class(msg.msgtype)
            except UnknownMessageTypeError as err:
                raise UnknownMessageTypeError(
                    f"cannot decode {msg.topic} [{msg.msgtype}]: {embedded_error}; {err}"
                ) from err
            self._classes[msg.msgtype] = cls
        try:
            return deserialize_message(msg.data, cls)
        except Exception as err:
            raise UnknownMessageTypeError(
                f"cannot decode {msg.topic} [{msg.msgtype}]: {embedded_error}; rclpy: {err}"
            ) from err

    def _store_for(self, topic: str, msgtype: str) -> Any:
        """A typestore that knows ``msgtype`` as this bag defines it."""
        if self._registry is None:
            self._registry = TypeRegistry()
        registry = self._registry
        if msgtype not in self._registered:
            msgdef = self.topics[topic].msgdef if topic in self.topics else ""
            if msgdef:
                types = get_types_from_msg(msgdef, msgtype)
                known = registry.typestore.fielddefs
                registry.typestore.register({k: v for k, v in types.items() if k not in known or k == msgtype})
            elif msgtype not in registry.typestore.fielddefs:
                registry.ensure(msgtype)  # raises UnknownMessageTypeError
            self._registered.add(msgtype)
        return registry.typestore
