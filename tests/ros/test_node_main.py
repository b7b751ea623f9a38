"""``klsac_common.node_main.run_node``, the one node entry: its ``on_shutdown`` hook runs once,
on SIGINT or SIGTERM, with the ROS context still valid, before the node is destroyed (what
trainer_node needs for its final checkpoint); without a hook a node starts and stops as
before, and a start error is one line and exit code 2. Each case runs a tiny node in a child
process (rclpy only, no workspace)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_domains import domain_id

ROOT = Path(__file__).resolve().parents[2]

_CHILD = """
import json, sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from klsac_common.node_main import run_node

out, mode = sys.argv[1], sys.argv[2]
events = []

class Tiny(Node):
    def __init__(self):
        super().__init__("tiny")
        if mode == "bad":
            raise ValueError("bad parameter")
        self.pub = self.create_publisher(String, "tiny_out", 1)
        self.create_timer(0.05, lambda: None)
        print("spinning", flush=True)

    def destroy_node(self):
        events.append("destroyed")
        json.dump(events, open(out, "w"))
        return super().destroy_node()

def hook(node):
    events.append(("hook", rclpy.ok(), node.context.ok()))
    node.pub.publish(String(data="final"))  # the context is valid: publishing works
    node.get_logger().info("final work done")

run_node("tiny", Tiny, None, on_shutdown=None if mode == "plain" else hook)
"""


def _tracebacks(stderr: str) -> int:
    """Tracebacks in a child's stderr, less rclpy 7.1.6's occasional ``Exception ignored in:
    <function Future.__del__ ...>`` at interpreter exit (seen with and without a hook)."""
    return stderr.count("Traceback") - stderr.count("Exception ignored in")


def _run(tmp_path: Path, mode: str, sig: int | None) -> tuple[subprocess.CompletedProcess[str], list]:
    out = tmp_path / f"{mode}.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src" / "klsac_common"), os.environ.get("PYTHONPATH", "")]),
               ROS_DOMAIN_ID=str(domain_id(1, 100)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(out), mode], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        if sig is not None:
            assert proc.stdout is not None
            deadline = time.monotonic() + 60
            while proc.stdout.readline().strip() != "spinning":
                assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.3)
            proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    return done, (json.loads(out.read_text()) if out.exists() else [])


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_on_shutdown_runs_once_with_a_valid_context_before_destroy(tmp_path: Path, sig: int) -> None:
    proc, events = _run(tmp_path, "hook", sig)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert events == [["hook", True, True], "destroyed"], proc.stderr[-2000:]
    assert "final work done" in proc.stderr and _tracebacks(proc.stderr) == 0, proc.stderr[-2000:]


@pytest.mark.ros
def test_without_a_hook_sigint_stops_the_node_quietly(tmp_path: Path) -> None:
    proc, events = _run(tmp_path, "plain", signal.SIGINT)
    assert proc.returncode == 0 and events == ["destroyed"], proc.stderr[-2000:]
    assert _tracebacks(proc.stderr) == 0, proc.stderr[-2000:]


@pytest.mark.ros
def test_a_start_error_is_one_line_and_exit_2_and_the_hook_does_not_run(tmp_path: Path) -> None:
    proc, events = _run(tmp_path, "bad", None)
    assert proc.returncode == 2 and events == []
    assert proc.stderr.strip().splitlines() == ["tiny: cannot start: bad parameter"], proc.stderr
