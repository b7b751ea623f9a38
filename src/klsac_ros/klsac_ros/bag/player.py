"""Replay a bag's topics with their recorded timing, like ``ros2 bag play``.

Messages are published as the stored CDR bytes (no decode/encode), at wall time
``t0 + (stamp - start) / rate``, where ``stamp`` is the recorded receive time. Options:
rate factor, start offset, duration, loop, topic filter, remapping, ``/clock``.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from .errors import MissingTopicError, UnknownMessageTypeError
from .options import PlayOptions
from .qos import publisher_qos
from .reader import BagMessage, BagReader
from .typesupport import message_class

__all__ = ["PlayStats", "BagPlayer", "run_play"]

_NS = 1_000_000_000
_SPIN_BELOW_NS = 1_000_000  # sleep until 1 ms before a deadline, then spin
_DRAIN_TIMEOUT_S = 2.0  # at the end, wait this long for reliable subscribers to acknowledge


@dataclass
class PlayStats:
    """What a replay did: counts per topic and how late publications were (ms)."""

    published: dict[str, int] = field(default_factory=dict)
    lateness_ms: list[float] = field(default_factory=list)
    loops: int = 0
    clock_ticks: int = 0
    skipped_topics: dict[str, str] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        late = np.asarray(self.lateness_ms) if self.lateness_ms else np.zeros(1)
        return {
            "published": dict(self.published),
            "messages": int(sum(self.published.values())),
            "loops": self.loops,
            "clock_ticks": self.clock_ticks,
            "lateness_ms_p50": float(np.percentile(late, 50)),
            "lateness_ms_p99": float(np.percentile(late, 99)),
            "lateness_ms_max": float(late.max()),
            "skipped_topics": dict(self.skipped_topics),
        }


class BagPlayer(Node):
    """A node that publishes a bag's messages with the recorded timing.

    Args:
        options: what and how to replay.
        node_name: the node's name.

    Raises:
        BagNotFoundError, BagCorruptError: the bag cannot be opened.
        MissingTopicError: a requested topic is not in the bag.
    """

    def __init__(self, options: PlayOptions, node_name: str = "klsac_bag_player") -> None:
        super().__init__(node_name)
        if options.rate <= 0 or not math.isfinite(options.rate):
            raise ValueError(f"rate must be > 0, got {options.rate}")
        self.options = options
        self.reader = BagReader(options.bag)
        if options.topics:
            self.reader.require(options.topics)
        selected = options.topics or sorted(self.reader.topics)
        self.stats = PlayStats()
        self.stop_requested = False
        self._replay_publishers: dict[str, Any] = {}
        for name in selected:
            info = self.reader.topics[name]
            try:
                cls = message_class(info.msgtype)
            except UnknownMessageTypeError as err:
                self.stats.skipped_topics[name] = str(err)
                self.get_logger().error(f"not replaying {name}: {err}")
                continue
            out = options.remap.get(name, name)
            self._replay_publishers[name] = self.create_publisher(
                cls, out, publisher_qos(info.offered_qos, options.qos_depth)
            )
        if not self._replay_publishers:
            raise MissingTopicError(f"nothing to replay from {options.bag}")
        self._clock_pub = None
        if options.clock_rate > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_msg_type = Clock
            self._clock_pub = self.create_publisher(
                Clock,
                "/clock",
                QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=1,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE,
                ),
            )

    @property
    def topics(self) -> list[str]:
        return sorted(self._replay_publishers)

    def close(self) -> None:
        self.reader.close()

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait until every replay publisher has a subscriber (or ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self.stop_requested:
            if all(p.get_subscription_count() > 0 for p in self._replay_publishers.values()):
                return True
            time.sleep(0.02)
        return all(p.get_subscription_count() > 0 for p in self._replay_publishers.values())

    def _sleep_until(self, deadline_ns: int) -> bool:
        """Sleep until ``time.monotonic_ns() >= deadline_ns``; ``False`` if stopped."""
        while not self.stop_requested:
            remaining = deadline_ns - time.monotonic_ns()
            if remaining <= 0:
                return True
            if remaining > _SPIN_BELOW_NS:
                time.sleep(min(0.1, (remaining - _SPIN_BELOW_NS) / _NS))
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        assert self._clock_pub is not None
        msg = self._clock_msg_type()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), _NS)
        self._clock_pub.publish(msg)
        self.stats.clock_ticks += 1

    def _messages(self, start_ns: int, stop_ns: int | None) -> Iterator[BagMessage]:
        return self.reader.messages(self._replay_publishers, start_ns=start_ns, stop_ns=stop_ns)

    def play(self) -> PlayStats:
        """Replay (once, or until stopped with ``loop``); returns the statistics."""
        opts = self.options
        if opts.wait_for_subscribers > 0:
            self.wait_for_subscribers(opts.wait_for_subscribers)
        if opts.delay > 0:
            self._sleep_until(time.monotonic_ns() + int(opts.delay * _NS))
        start_ns = self.reader.start_ns + int(opts.start_offset * _NS)
        stop_ns = None if opts.duration is None else start_ns + int(opts.duration * _NS)
        clock_period = int(_NS / opts.clock_rate) if opts.clock_rate > 0 else 0
        while not self.stop_requested:
            wall0 = time.monotonic_ns()
            next_clock = wall0
            for msg in self._messages(start_ns, stop_ns):
                target = wall0 + int((msg.log_ns - start_ns) / opts.rate)
                while clock_period and next_clock <= target and not self.stop_requested:
                    if not self._sleep_until(next_clock):
                        break
                    self._publish_clock(start_ns + int((next_clock - wall0) * opts.rate))
                    next_clock += clock_period
                if not self._sleep_until(target):
                    break
                self._replay_publishers[msg.topic].publish(msg.data)
                self.stats.lateness_ms.append((time.monotonic_ns() - target) / 1e6)
                self.stats.published[msg.topic] = self.stats.published.get(msg.topic, 0) + 1
            self.stats.loops += 1
            if not opts.loop:
                break
        self.drain(_DRAIN_TIMEOUT_S)
        return self.stats

    def drain(self, timeout_s: float) -> bool:
        """Wait until every reliable subscriber has acknowledged what was published.

        Without this, destroying the node right after the last ``publish`` can drop the
        messages still in flight (seen: the last of 120 lost at rate 2). Best-effort
        publishers return at once.

        Returns:
            True when everything was acknowledged within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        ok = True
        for pub in self._replay_publishers.values():
            left = max(0.0, deadline - time.monotonic())
            ok = pub.wait_for_all_acked(Duration(nanoseconds=int(left * _NS))) and ok
        return ok


def run_play(options: PlayOptions, *, args: list[str] | None = None) -> PlayStats:
    """Replay until the end (or SIGINT/SIGTERM); returns the statistics."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    player: BagPlayer | None = None

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        if player is not None:
            player.stop_requested = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        player = BagPlayer(options)
        stats = player.play()
    finally:
        if player is not None:
            player.close()
            player.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stats
