"""Record topics to a rosbag2 bag, like ``ros2 bag record``, from rclpy.

The recorder subscribes with ``raw=True``, so it stores the CDR bytes exactly as they
arrived, stamped with the middleware's receive time (``log_time``) and the publisher's
send time (``publish_time``). It polls the graph, so topics that appear later are picked
up; each subscription's QoS is chosen to match the topic's publishers
(:func:`~klsac_ros.bag.qos.subscription_qos`), and their offered profiles are stored.
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .errors import UnknownMessageTypeError
from .options import RecordOptions
from .qos import subscription_qos, to_bag_qos
from .storage import BagWriter
from .typesupport import TypeRegistry, message_class

__all__ = ["BagRecorder", "default_bag_name", "wanted_topic", "run_record"]

_NEVER_BY_PATTERN = ("/rosout", "/parameter_events")


def default_bag_name(now: datetime | None = None) -> Path:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` as ``ros2 bag record`` names bags."""
    return Path((now or datetime.now()).strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))


def wanted_topic(name: str, options: RecordOptions, pattern: re.Pattern[str] | None = None) -> bool:
    """Whether ``name`` is to be recorded under ``options``."""
    if options.exclude and re.search(options.exclude, name):
        return False
    if name in options.topics or (options.cameras and name in options.camera_topics):
        return True
    if name in _NEVER_BY_PATTERN:
        return False
    if options.all_topics:
        return True
    regex = pattern or (re.compile(options.regex) if options.regex else None)
    return bool(regex and regex.search(name))


class BagRecorder(Node):
    """A node that records the chosen topics into a :class:`~klsac_ros.bag.storage.BagWriter`.

    Args:
        options: what and how to record.
        registry: where message definitions come from.
        node_name: the node's name.
    """

    def __init__(
        self,
        options: RecordOptions,
        registry: TypeRegistry | None = None,
        node_name: str = "klsac_bag_recorder",
    ) -> None:
        super().__init__(node_name)
        self.options = options
        self.registry = registry or TypeRegistry()
        self.path = Path(options.output) if options.output else default_bag_name()
        self.writer = BagWriter(
            self.path,
            storage=options.storage,
            compression=options.compression,
            chunk_size=options.chunk_size,
            flush_period=options.flush_period,
            custom_data={"recorded_by": "klsac_ros.bag"},
        )
        self._topic_pattern = re.compile(options.regex) if options.regex else None
        self._recording: dict[str, Any] = {}
        self._unrecordable: set[str] = set()
        self._record_started = time.monotonic()
        self.done = False
        self.discover()
        self._graph_poll_timer = self.create_timer(options.poll_period, self.discover)
        self._bag_flush_timer = self.create_timer(
            max(0.05, min(options.flush_period, 1.0)), self._on_flush_timer
        )
        self.get_logger().info(f"recording to {self.path} ({options.storage})")

    @property
    def recorded_topics(self) -> list[str]:
        return sorted(self._recording)

    def discover(self) -> None:
        """Subscribe to every wanted topic that has publishers and is not subscribed yet."""
        for name, types in self.get_topic_names_and_types():
            if name in self._recording or name in self._unrecordable:
                continue
            if not wanted_topic(name, self.options, self._topic_pattern):
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # wait for a publisher, to match its QoS
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warning(f"{name} has several types {types}; recording {msgtype}")
            try:
                cls = message_class(msgtype)
                msgdef, type_hash = self.registry.definition(msgtype)
            except UnknownMessageTypeError as err:
                self._unrecordable.add(name)
                self.get_logger().error(f"not recording {name}: {err}")
                continue
            advertised = str(publishers[0].topic_type_hash)
            if advertised.startswith("RIHS01_") and advertised != type_hash:
                self.get_logger().warning(
                    f"{name}: publisher type hash {advertised} differs from the local "
                    f"definition's {type_hash}; storing the publisher's"
                )
                type_hash = advertised
            qos = subscription_qos([p.qos_profile for p in publishers], self.options.qos_depth)
            topic_id = self.writer.add_topic(
                name,
                msgtype,
                msgdef=msgdef,
                type_hash=type_hash,
                offered_qos=[to_bag_qos(p.qos_profile) for p in publishers],
            )
            callback: Any = self._callback(topic_id)  # (bytes, message info): rclpy accepts both
            self._recording[name] = self.create_subscription(cls, name, callback, qos, raw=True)
            self.get_logger().info(f"subscribed to {name} [{msgtype}]")

    def _callback(self, topic_id: int) -> Callable[[bytes, dict[str, Any]], None]:
        writer = self.writer

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if self.done:
                return
            received = int(info.get("received_timestamp") or 0) or time.time_ns()
            sent = int(info.get("source_timestamp") or 0) or received
            writer.write(topic_id, received, data, sent, int(info.get("publication_sequence_number") or 0))
            limit = self.options.max_messages
            if limit is not None and writer.message_count >= limit:
                self.done = True

        return on_message

    def _on_flush_timer(self) -> None:
        self.writer.maybe_flush()
        limit = self.options.max_duration
        if limit is not None and time.monotonic() - self._record_started >= limit:
            self.done = True

    def close(self) -> None:
        """Finalise the bag (idempotent); subscriptions stop storing."""
        self.done = True
        self.writer.close()

    def summary(self) -> str:
        """Per-topic message counts, as text."""
        lines = [f"bag {self.path}: {self.writer.message_count} message(s)"]
        for record in self.writer.topics.values():
            lines.append(f"  {record.name} [{record.msgtype}]: {record.count}")
        return "\n".join(lines)


def run_record(options: RecordOptions, *, args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM (or a limit), then close the bag. Returns an exit code."""
    stop = {"flag": False}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        stop["flag"] = True

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder: BagRecorder | None = None
    executor = SingleThreadedExecutor()
    try:
        recorder = BagRecorder(options)
        executor.add_node(recorder)
        while not stop["flag"] and not recorder.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        if recorder is not None:
            recorder.close()
            print(recorder.summary(), flush=True)
            executor.remove_node(recorder)
            recorder.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
