"""Fixtures of the bag tests: an isolated ROS domain per module, child processes that are
always killed, and small bags made without a ROS graph."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from bag_procs import Children
from ros_domains import domain_id

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


@pytest.fixture(scope="module")
def ros_env() -> dict[str, str]:
    """Environment for child processes: a random domain, localhost discovery, src on path."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id(1, 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    paths = [str(REPO / "src" / p) for p in ("klsac_common", "klsac_ros", "klsac_core", "ur5_sim_bridge", "perception")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def children(ros_env: dict[str, str]) -> Iterator[Children]:
    kids = Children(ros_env)
    try:
        yield kids
    finally:
        kids.kill_all()
