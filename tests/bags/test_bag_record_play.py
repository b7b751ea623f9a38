"""Record and replay across processes (rclpy + FastDDS, an isolated domain per module).

Round trip: a test process publishes index-derived JointState / Float64MultiArray /
PoseStamped messages (one topic appears later); the recorder (``python -m klsac_ros.bag
record``) stores them; the bag is read back with rosbags and, independently, with the
mcap library + rclpy's deserializer. Replay: ``play`` publishes a bag with irregular
stamps; a logger process checks arrival times against the stamps.
"""

from __future__ import annotations

import json
import signal
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from bag_procs import Child, Children
from bag_testutil import make_bag
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from klsac_ros.bag.errors import BagCorruptError
from klsac_ros.bag.reader import BagReader
from klsac_ros.bag.repair import repair, salvage

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.serial]  # replay timing is measured

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / "known_publisher.py"
LOGGER = HERE / "arrival_logger.py"
JS, CMD, POSE = "/joint_states", "/forward_position_controller/commands", "/klsac/object_pose"
TYPES = {JS: JointState, CMD: Float64MultiArray, POSE: PoseStamped}

#: Replay tolerance on this 2-core machine (shared with other jobs): |arrival offset -
#: stamp offset / rate| about its median, 95th percentile and worst message.
REPLAY_P95_MS = 5.0
REPLAY_MAX_MS = 50.0


def _index(topic: str, msg: Any) -> int:
    if topic == JS:
        return int(round(msg.position[0] / 0.01))
    if topic == CMD:
        return int(msg.data[0])
    return int(msg.pose.position.x)


def _check_content(topic: str, i: int, msg: Any) -> None:
    if topic == JS:
        assert list(msg.name)[0] == "shoulder_pan_joint"
        np.testing.assert_allclose(msg.position, [i * 0.01 + j for j in range(6)])
        assert msg.header.stamp.sec == i and msg.header.frame_id == "base"
    elif topic == CMD:
        np.testing.assert_allclose(msg.data, [i + 0.5 * j for j in range(6)])
    else:
        assert msg.pose.position.y == -i and msg.header.frame_id == "world"


def _record(children: Children, bag: Path, *extra: str) -> Child:
    rec = children.bag("record", "-o", str(bag), "--poll-period", "0.2", *extra)
    rec.wait_for_line("recording to", 30)
    return rec


def _publish(children: Children, count: int, rate: float, *extra: str) -> list[dict]:
    pub = children.start(PUBLISHER, str(count), str(rate), *extra)
    out = pub.finish(60)
    assert pub.returncode == 0, out
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def _stop(proc: Child, sig: int = signal.SIGINT) -> str:
    proc.send_signal(sig)
    out = proc.finish(30)
    assert proc.returncode == 0, out
    return out


def test_record_round_trip_mcap(children: Children, tmp_path: Path) -> None:
    bag = tmp_path / "run"
    rec = _record(children, bag)
    sent = _publish(children, 300, 100.0, "--late-after", "1.0")
    out = _stop(rec)
    assert "900 message(s)" in out, out
    assert {s["topic"]: s["count"] for s in sent} == {JS: 300, CMD: 300, POSE: 300}
    first = min(s["first"] for s in sent)
    last = max(s["last"] for s in sent)

    # reader 1: rosbags (metadata + strict CDR decoding of the wire bytes)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {JS: 300, CMD: 300, POSE: 300}
        seen: dict[str, list[int]] = {t: [] for t in TYPES}
        for conn, stamp, raw in reader.messages():
            assert first - 5_000_000 <= stamp <= last + 50_000_000  # receive time
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            i = _index(conn.topic, msg)
            _check_content(conn.topic, i, msg)
            seen[conn.topic].append(i)
    assert all(v == list(range(300)) for v in seen.values())

    # reader 2: mcap library + rclpy deserializer, independent of rosbags
    with (bag / "run_0.mcap").open("rb") as stream:
        mreader = make_reader(stream)
        summary = mreader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 900
        seen2: dict[str, list[int]] = {t: [] for t in TYPES}
        for schema, channel, message in mreader.iter_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            msg = deserialize_message(message.data, TYPES[channel.topic])
            i = _index(channel.topic, msg)
            _check_content(channel.topic, i, msg)
            seen2[channel.topic].append(i)
            assert message.publish_time <= message.log_time + 1_000_000
    assert all(v == list(range(300)) for v in seen2.values())

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert qos[JS][0]["reliability"] == "reliable" and qos[JS][0]["durability"] == "volatile"


def test_record_sqlite3_best_effort_sigterm(children: Children, tmp_path: Path) -> None:
    """sqlite3 storage, a best-effort publisher (matched by QoS), stopped by SIGTERM."""
    bag = tmp_path / "run"
    rec = _record(children, bag, "-s", "sqlite3", JS, CMD)
    _publish(children, 100, 100.0, "--best-effort", "--late-after", "0.2", "--wait-sub", "5")
    _stop(rec, signal.SIGTERM)
    with BagReader(bag) as reader:
        assert reader.storage == "sqlite3"
        assert set(reader.topics) == {JS, CMD}  # POSE not asked for
        assert reader.topics[JS].offered_qos[0].reliability.name == "BEST_EFFORT"
        assert reader.topics[JS].count >= 95  # best effort on localhost: (almost) all
        values = [reader.decode(m).data[0] for m in reader.messages([CMD])]
    assert values == sorted(values)


def test_sigkill_loses_at_most_the_last_flush(children: Children, tmp_path: Path) -> None:
    bag = tmp_path / "run"
    flush = 0.25
    rec = _record(children, bag, "--flush-period", str(flush), JS, CMD, POSE)
    pub = children.start(PUBLISHER, "1000", "100", "--late-after", "0.2")
    rec.wait_for_line(f"subscribed to {POSE}", 30)  # all three topics are being recorded
    time.sleep(3.0)  # ~0.5 s until the publisher sees the subscriptions, then ~2.5 s of data
    killed_at = time.time_ns()
    rec.send_signal(signal.SIGKILL)
    rec.finish(10)
    pub.send_signal(signal.SIGTERM)
    pub.finish(10)

    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagCorruptError, match="repair"):
        BagReader(bag)
    scan = salvage(bag)
    assert set(scan.topics) == {JS, CMD, POSE}
    stamps = [m[1] for m in scan.messages]
    start = min(stamps)
    expected = (killed_at - start) / 1e9 * 100  # per topic, sent before the kill
    assert expected > 100, (expected, rec.output)
    for name, topic in scan.topics.items():
        # at most one flush period (+ the chunk being built, scheduling slack) is lost
        assert topic.count >= expected - (flush + 0.25) * 100, (name, topic.count, expected)
    fixed = tmp_path / "fixed"
    repair(bag, fixed)
    with BagReader(fixed) as reader:
        cmds = [reader.decode(m).data[0] for m in reader.messages([CMD])]
    assert cmds == [float(i) for i in range(len(cmds))]  # an unbroken prefix
    with (fixed / "fixed_0.mcap").open("rb") as stream:
        stats = make_reader(stream).get_summary().statistics  # type: ignore[union-attr]
        assert stats is not None and stats.message_count == scan.message_count


def _timing_bag(path: Path) -> tuple[list[int], list[float]]:
    rng = np.random.default_rng(3)
    gaps = rng.uniform(0.004, 0.040, size=120)
    stamps = (1_800_000_000_000_000_000 + np.cumsum(gaps) * 1e9).astype(np.int64).tolist()
    make_bag(path, [("/replay/cmd", "std_msgs/msg/Float64MultiArray", int(s), {"data": [float(i)]})
                    for i, s in enumerate(stamps)])
    return stamps, [float(i) for i in range(len(stamps))]


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_timing_and_clock(children: Children, tmp_path: Path, rate: float) -> None:
    bag = tmp_path / "timing"
    stamps, _ = _timing_bag(bag)
    logger = children.start(LOGGER, "/replay/cmd", str(len(stamps)), "40", "--clock")
    logger.wait_for_line("READY", 30)
    play = children.bag("play", str(bag), "--rate", str(rate), "--clock", "50",
                        "--wait-for-subscribers", "20", "--delay", "0.5")
    out = logger.finish(60)
    result = json.loads(out.strip().splitlines()[-1])
    play_out = play.finish(30)
    assert play.returncode == 0, play_out
    arrivals = result["arrivals"]
    assert [a[1] for a in arrivals] == [float(i) for i in range(len(stamps))]
    t0, s0 = arrivals[0][0], stamps[0]
    offsets = np.array([(a[0] - t0) - (s - s0) / rate for a, s in zip(arrivals, stamps)]) / 1e6
    # the schedule is anchored when playback starts; a constant delivery latency is not a
    # timing error, so errors are taken about the median offset
    errors_ms = np.abs(offsets - np.median(offsets))
    p95 = float(np.percentile(errors_ms, 95))
    assert p95 <= REPLAY_P95_MS and max(errors_ms) <= REPLAY_MAX_MS, (p95, max(errors_ms))
    # /clock carries bag time, advancing at `rate` x wall time
    clock = result["clock"]
    assert len(clock) >= 0.5 * 50 * (stamps[-1] - stamps[0]) / 1e9 / rate
    bag_times = [c[1] for c in clock]
    assert bag_times == sorted(bag_times) and s0 <= bag_times[0] and bag_times[-1] <= stamps[-1]
    walls = np.array([c[0] for c in clock], dtype=float)
    slope = np.polyfit(walls - walls[0], np.array(bag_times, dtype=float) - bag_times[0], 1)[0]
    assert slope == pytest.approx(rate, rel=0.05)
    stats = json.loads(play_out[play_out.index("{"):])
    assert stats["messages"] == len(stamps) and stats["lateness_ms_p50"] < 5.0


def test_replay_offset_duration_filter_loop(children: Children, tmp_path: Path) -> None:
    bag = tmp_path / "two"
    t0 = 1_800_000_000_000_000_000
    msgs = []
    for i in range(40):  # 2 s at 20 Hz on two topics
        msgs.append(("/a", "std_msgs/msg/Float64MultiArray", t0 + i * 50_000_000, {"data": [float(i)]}))
        msgs.append(("/b", "std_msgs/msg/Float64MultiArray", t0 + i * 50_000_000 + 1, {"data": [float(i)]}))
    make_bag(bag, msgs)
    play = children.bag("play", str(bag), "--topics", "/a", "--start-offset", "1.0",
                        "--duration", "0.5", "--rate", "4", "--remap", "/a:=/renamed")
    out = play.finish(30)
    assert play.returncode == 0, out
    stats = json.loads(out[out.index("{"):])
    assert stats["published"] == {"/a": 10}  # stamps in [1.0, 1.5) s, /b filtered out

    loop = children.bag("play", str(bag), "--loop", "--rate", "10")
    time.sleep(3.5)  # ~1 s start-up, then 0.2 s per pass
    loop.send_signal(signal.SIGINT)
    out = loop.finish(30)
    assert loop.returncode == 0, out
    stats = json.loads(out[out.index("{"):])
    assert stats["loops"] >= 2 and stats["published"]["/a"] >= 80

    missing = children.bag("play", str(bag), "--topics", "/nope")
    out = missing.finish(30)
    assert missing.returncode == 2 and "/nope" in out


def test_replay_into_recorder(children: Children, tmp_path: Path) -> None:
    """play -> record reproduces the bag: same messages, same relative timing (ms)."""
    src = tmp_path / "timing"
    stamps, values = _timing_bag(src)
    rec = _record(children, tmp_path / "copy", "/replay/cmd")
    play = children.bag("play", str(src), "--wait-for-subscribers", "20", "--delay", "0.5")
    out = play.finish(60)
    assert play.returncode == 0, out
    time.sleep(0.3)
    _stop(rec)
    with BagReader(tmp_path / "copy") as reader:
        got = list(reader.messages())
        assert [reader.decode(m).data[0] for m in got] == values
    offsets = [(m.log_ns - got[0].log_ns) - (s - stamps[0]) for m, s in zip(got, stamps)]
    centre = statistics.median(offsets)
    assert statistics.median(abs(o - centre) for o in offsets) / 1e6 < REPLAY_P95_MS
