"""Damaged bags: truncated, bit-flipped, unfinalised, garbage, unknown types."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest
from bag_testutil import make_bag

from klsac_ros.bag.__main__ import main
from klsac_ros.bag.errors import BagCorruptError, BagNotFoundError, UnknownMessageTypeError
from klsac_ros.bag.info import bag_info
from klsac_ros.bag.reader import BagMessage, BagReader
from klsac_ros.bag.repair import repair, salvage

FLOATS = "std_msgs/msg/Float64MultiArray"
N = 400


def _stream(n: int = N) -> list[tuple[str, str, int, dict]]:
    return [("/cmd", FLOATS, 1_000_000_000 + i * 1_000_000, {"data": [float(i)] * 8})
            for i in range(n)]


@pytest.fixture
def unfinalised(tmp_path: Path) -> Path:
    """A recording 'killed' after its chunks reached the disk: no summary, no metadata.yaml."""
    bag = tmp_path / "bag"
    writer = make_bag(bag, _stream(), chunk_size=4096, close=False)
    writer.flush()  # what the periodic flush leaves on disk; then the process dies
    return bag


def _values(bag: Path) -> list[float]:
    with BagReader(bag) as reader:
        return [reader.decode(m).data[0] for m in reader.messages()]


def test_unfinalised_bag_is_refused_with_hint_and_repaired(unfinalised: Path) -> None:
    with pytest.raises(BagCorruptError, match="metadata.yaml.*repair"):
        BagReader(unfinalised)
    result = repair(unfinalised)
    assert result.message_count == N and not result.complete
    assert _values(unfinalised.with_name("bag_repaired")) == [float(i) for i in range(N)]


@pytest.mark.parametrize("cut", [1, 100, 3000, 20000])
def test_truncated_mcap_keeps_whole_chunks(unfinalised: Path, cut: int) -> None:
    path = unfinalised / "bag_0.mcap"
    size = path.stat().st_size
    os.truncate(path, size - cut)
    scan = salvage(unfinalised)
    assert any("truncated record" in p or "file ends" in p for p in scan.problems)
    # chunks are ~4 KiB: at most the chunk the cut fell in (and those after it) is lost
    lost_bytes_bound = cut + 2 * 4096
    assert N - scan.message_count <= lost_bytes_bound // 60 + 1
    values = [float(i) for i in range(scan.message_count)]
    out = repair(unfinalised, unfinalised.parent / "fixed")
    assert out.message_count == scan.message_count
    assert _values(unfinalised.parent / "fixed") == values  # a prefix, in order


def test_corrupted_chunk_is_skipped_rest_kept(unfinalised: Path) -> None:
    path = unfinalised / "bag_0.mcap"
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle] ^= 0xFF  # a flipped bit inside some chunk's payload
    path.write_bytes(bytes(data))
    scan = salvage(unfinalised)
    assert scan.chunks_lost == 1 and scan.chunks_ok > 5
    assert any("damaged record" in p and "crc" in p.lower() for p in scan.problems)
    assert N - 100 < scan.message_count < N


def test_finalised_bag_truncated_after_close(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    make_bag(bag, _stream(), chunk_size=4096)
    path = bag / "bag_0.mcap"
    os.truncate(path, path.stat().st_size - 50)  # footer gone, metadata.yaml still there
    with pytest.raises(BagCorruptError, match="cannot open bag.*repair"):
        BagReader(bag)
    info = bag_info(bag)
    assert not info["ok"] and info["message_count"] == N  # data section intact
    assert "repair" in info["hint"]


def test_info_of_damaged_bag_reports_readable_part(
    unfinalised: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["info", str(unfinalised), "--json"]) == 1
    info = json.loads(capsys.readouterr().out)
    assert info["ok"] is False and "metadata.yaml" in info["error"]
    assert info["topics"]["/cmd"]["count"] == N
    assert main(["repair", str(unfinalised), "-o", str(unfinalised.parent / "r")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["info", str(unfinalised.parent / "r")]) == 0


def test_garbage_and_empty_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "garbage"
    bag.mkdir()
    (bag / "garbage_0.mcap").write_bytes(os.urandom(5000))
    scan = salvage(bag)
    assert scan.message_count == 0 and "bad magic" in scan.problems[0]
    with pytest.raises(BagCorruptError, match="no readable message"):
        repair(bag)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagNotFoundError, match="no .mcap or .db3"):
        salvage(empty)
    (empty / "empty_0.mcap").write_bytes(b"")
    assert main(["repair", str(empty)]) == 2
    assert "no readable message" in capsys.readouterr().err


def test_corrupted_metadata_yaml(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    make_bag(bag, _stream(20))
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    with pytest.raises(BagCorruptError, match="cannot open bag"):
        BagReader(bag)
    assert bag_info(bag)["message_count"] == 20


def test_unfinalised_sqlite3_keeps_committed_rows(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = make_bag(bag, _stream(100), storage="sqlite3", close=False)
    writer.flush()  # commit, as the periodic flush does; then "crash"
    copy = tmp_path / "crashed"
    shutil.copytree(bag, copy)  # the db file as it is on disk now, without close()
    (copy / "bag_0.db3").rename(copy / "crashed_0.db3")
    with pytest.raises(BagCorruptError, match="metadata.yaml"):
        BagReader(copy)
    scan = salvage(copy)
    assert scan.message_count == 100
    repair(copy, tmp_path / "fixed", storage="sqlite3")
    assert _values(tmp_path / "fixed") == [float(i) for i in range(100)]
    db = sqlite3.connect(tmp_path / "fixed" / "fixed_0.db3")
    assert db.execute("SELECT count(*) FROM messages").fetchone()[0] == 100


def test_unknown_type_names_the_type(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    make_bag(bag, _stream(2))
    with BagReader(bag) as reader:
        stray = BagMessage("/x", "ghost_msgs/msg/Nope", 0, b"\x00\x01\x00\x00")
        reader.topics["/x"] = reader.topics["/cmd"].__class__("/x", "ghost_msgs/msg/Nope", 1)
        with pytest.raises(UnknownMessageTypeError, match="ghost_msgs/msg/Nope"):
            reader.decode(stray)
