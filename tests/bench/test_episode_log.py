"""Run logs: round trip, NaN handling, atomic replacement."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from klsac_bench.episode_log import EpisodeRecord, RunLog, episode_record_from_info
from klsac_bench.errors import RunLogError


def test_round_trip_with_nan(tmp_path: Path) -> None:
    log = RunLog("sac", "grasp", 3, target_episodes=5, checkpoint="ckpt_0000001")
    log.episodes.append(episode_record_from_info(
        episode=1, ret=-2.5, length=20, info={"success": True}, truncated=True,
        collision_seen=False, env_steps=20, wall_time=0.1))
    path = tmp_path / "log.json"
    log.save(path)
    assert not list(tmp_path.glob(".*tmp"))  # temp file renamed away
    back = RunLog.load(path)
    rec = back.episodes[0]
    assert isinstance(rec, EpisodeRecord) and rec.success and rec.truncated
    assert math.isnan(rec.dist_object_gripper)
    assert json.loads(path.read_text())["status"] == "running"
    assert back.n_episodes == 1 and back.env_steps == 20 and not back.finished


def test_malformed_log_raises(tmp_path: Path) -> None:
    path = tmp_path / "log.json"
    path.write_text('{"format": 1, "algo": "a"}')
    with pytest.raises(RunLogError, match="malformed"):
        RunLog.load(path)
    path.write_text("{not json")
    with pytest.raises(RunLogError):
        RunLog.load(path)
