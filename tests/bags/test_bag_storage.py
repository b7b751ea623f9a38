"""Bag writer and reader without a ROS graph: layout, metadata, readers, custom types."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from bag_testutil import REGISTRY, make_bag, serialize
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

from klsac_ros.bag.__main__ import main
from klsac_ros.bag.errors import (
    BagNotFoundError,
    BagWriteError,
    MissingTopicError,
    UnknownMessageTypeError,
)
from klsac_ros.bag.options import PlayOptions, RecordOptions, load_config
from klsac_ros.bag.reader import BagReader
from klsac_ros.bag.storage import BagWriter
from klsac_ros.bag.typesupport import TypeRegistry, message_class, normalize_type

REPO = Path(__file__).resolve().parents[2]
FLOATS = "std_msgs/msg/Float64MultiArray"
POSE = "geometry_msgs/msg/PoseStamped"
JS = "sensor_msgs/msg/JointState"


def _messages(n: int = 50) -> list[tuple[str, str, int, dict[str, Any]]]:
    out: list[tuple[str, str, int, dict[str, Any]]] = []
    for i in range(n):
        t = 1_700_000_000_000_000_000 + i * 10_000_000
        out.append(("/cmd", FLOATS, t, {"data": [float(i)] * 6}))
        out.append(("/js", JS, t + 1, {"name": ["a", "b"], "position": [i, -i]}))
        if i % 5 == 0:
            out.append(("/pose", POSE, t + 2, {"header": {"frame_id": "world"},
                                                "pose": {"position": {"x": float(i)}}}))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_rosbags(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    make_bag(bag, _messages(), storage=storage)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        assert reader.message_count == 50 + 50 + 10
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {"/cmd": 50, "/js": 50, "/pose": 10}
        cmds: list[Any] = [typestore.deserialize_cdr(raw, c.msgtype) for c, _t, raw in
                reader.messages(connections=[c for c in reader.connections if c.topic == "/cmd"])]
    assert [m.data[0] for m in cmds] == [float(i) for i in range(50)]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == storage
    assert meta["relative_file_paths"] == [f"bag_0.{'mcap' if storage == 'mcap' else 'db3'}"]
    assert meta["duration"]["nanoseconds"] == 49 * 10_000_000 + 1
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in meta["topics_with_message_count"]}
    # the hashes rosidl generated for these types (share/std_msgs/msg/*.json)
    assert hashes["/cmd"] == "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"


def test_mcap_layout_matches_rosbag2(tmp_path: Path) -> None:
    """Profile, schema encoding, channel metadata and the rosbag2 metadata record."""
    bag = tmp_path / "bag"
    make_bag(bag, _messages(10))
    with (bag / "bag_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None
        assert header.profile == "ros2"
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {FLOATS, JS, POSE}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        assert b"MSG: std_msgs/Header" in schemas[JS].data
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            assert "offered_qos_profiles" in channel.metadata
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "rosbag2" in metadata
        inner = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
        assert inner["version"] == 9 and inner["message_count"] == 10 + 10 + 2
        # independent decode: mcap bytes -> rclpy deserializer
        values = [deserialize_message(m.data, Float64MultiArray).data[0]
                  for _s, c, m in reader.iter_messages(topics=["/cmd"])]
    assert values == [float(i) for i in range(10)]


def test_flush_period_closes_chunks(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", flush_period=0.0)
    msgdef, type_hash = REGISTRY.definition(FLOATS)
    topic = writer.add_topic("/cmd", FLOATS, msgdef=msgdef, type_hash=type_hash)
    for i in range(5):
        writer.write(topic, 1000 + i, serialize(FLOATS, data=[float(i)]))
    size_before_close = (tmp_path / "bag" / "bag_0.mcap").stat().st_size
    assert size_before_close > 5 * 40  # every message already on disk
    writer.close()
    with (tmp_path / "bag" / "bag_0.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.chunk_count == 5


def test_writer_refuses_existing_path_and_bad_options(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagWriteError, match="exists already"):
        BagWriter(tmp_path / "exists")
    with pytest.raises(BagWriteError, match="unknown storage"):
        BagWriter(tmp_path / "a", storage="bag1")
    with pytest.raises(BagWriteError, match="compression"):
        BagWriter(tmp_path / "b", storage="sqlite3", compression="zstd")


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_compressed_chunks_readable(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag, compression=compression)
    msgdef, type_hash = REGISTRY.definition(FLOATS)
    topic = writer.add_topic("/cmd", FLOATS, msgdef=msgdef, type_hash=type_hash)
    for i in range(100):
        writer.write(topic, 1000 + i, serialize(FLOATS, data=[float(i)] * 64))
    writer.close()
    with BagReader(bag) as reader:
        assert [reader.decode(m).data[0] for m in reader.messages()] == [float(i) for i in range(100)]


def test_empty_bag(tmp_path: Path) -> None:
    BagWriter(tmp_path / "bag").close()
    with BagReader(tmp_path / "bag") as reader:
        assert reader.message_count == 0 and reader.topics == {}
        assert list(reader.messages()) == []


def test_custom_type_from_share_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A type outside the standard set is learnt from share/<pkg>/msg and embedded."""
    share = tmp_path / "prefix" / "share" / "demo_interfaces" / "msg"
    share.mkdir(parents=True)
    (share / "Transition.msg").write_text(
        "# one step\nstd_msgs/Header header\nfloat64[] obs\nfloat64[] action\nfloat64 reward\n"
        "bool terminated\nbool truncated\nStep step\n"
    )
    (share / "Step.msg").write_text("uint32 episode\nuint32 index\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    registry = TypeRegistry()
    msgdef, type_hash = registry.definition("demo_interfaces/msg/Transition")
    assert "MSG: demo_interfaces/Step" in msgdef and type_hash.startswith("RIHS01_")
    store = registry.typestore
    cls = store.types["demo_interfaces/msg/Transition"]
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="")
    msg = cls(header=header, obs=np.arange(3.0), action=np.ones(2), reward=1.5,
              terminated=False, truncated=True,
              step=store.types["demo_interfaces/msg/Step"](episode=4, index=7))
    raw = bytes(store.serialize_cdr(msg, "demo_interfaces/msg/Transition"))
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        tid = writer.add_topic("/t", "demo_interfaces/msg/Transition", msgdef=msgdef, type_hash=type_hash)
        writer.write(tid, 5, raw)
    # decoded from the bag's embedded definition: the package is not importable here
    with BagReader(bag) as reader:
        (stored,) = list(reader.messages())
        decoded = reader.decode(stored)
    assert decoded.step.index == 7 and decoded.reward == 1.5
    np.testing.assert_array_equal(decoded.obs, [0.0, 1.0, 2.0])


def test_typesupport_errors() -> None:
    assert normalize_type("std_msgs/Float64") == "std_msgs/msg/Float64"
    with pytest.raises(UnknownMessageTypeError, match="not a message type"):
        normalize_type("Float64")
    with pytest.raises(UnknownMessageTypeError, match="not importable"):
        message_class("no_such_pkg/msg/Thing")
    with pytest.raises(UnknownMessageTypeError, match="has no message"):
        message_class("std_msgs/msg/NoSuchThing")
    with pytest.raises(UnknownMessageTypeError, match="no definition"):
        TypeRegistry().definition("no_such_pkg/msg/Thing")
    assert message_class("std_msgs/msg/Float64MultiArray") is Float64MultiArray


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(BagNotFoundError):
        BagReader(tmp_path / "nothing")
    make_bag(tmp_path / "bag", _messages(3))
    with BagReader(tmp_path / "bag") as reader, pytest.raises(MissingTopicError, match="/nope"):
        reader.require(["/cmd", "/nope"])


def test_info_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_bag(tmp_path / "bag", _messages(5))
    assert main(["info", str(tmp_path / "bag"), "--json", "--verify"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["ok"] and info["message_count"] == 11
    assert info["topics"]["/js"] == {"type": JS, "count": 5, "type_hash": info["topics"]["/js"]["type_hash"]}
    assert main(["info", str(tmp_path / "bag")]) == 0
    assert "/pose" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "missing")]) == 2


def test_config_file_matches_defaults() -> None:
    """config/bag.yaml holds exactly the built-in defaults (one source of truth each way)."""
    config = load_config(REPO / "config" / "bag.yaml")
    record, play = RecordOptions(), PlayOptions()
    for key, value in config["record"].items():
        assert getattr(record, key) == value, key
    for key, value in config["play"].items():
        assert getattr(play, key) == value, key
