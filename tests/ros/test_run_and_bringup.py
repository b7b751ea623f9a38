"""`ros2 run` rule, nodes.yaml profiles and the bring-up supervisor (fake packages, no ROS)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from klsac_ros.bringup import Supervisor
from klsac_ros.nodes_config import (
    ConfigError,
    NodeSpec,
    Profile,
    format_param_value,
    load_profile,
    parse_override,
    profile_nodes,
)
from klsac_ros.run import ExecutableNotFoundError, command_for, find_executable, list_executables

ROOT = Path(__file__).resolve().parents[2]


def _fake_prefix(root: Path, pkg: str, exes: dict[str, str]) -> Path:
    prefix = root / pkg
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).write_text("")
    (prefix / "lib" / pkg).mkdir(parents=True)
    for name, body in exes.items():
        exe = prefix / "lib" / pkg / name
        exe.write_text(f"#!{sys.executable}\n{body}\n")
        exe.chmod(0o755)
    return prefix


@pytest.fixture
def fake_index(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    marker = tmp_path / "events"
    body_ok = (
        "import signal, sys, time, pathlib\n"
        f"m = pathlib.Path({str(marker)!r})\n"
        "def stop(*a):\n"
        "    m.open('a').write('stopped ' + sys.argv[0] + '\\n'); sys.exit(0)\n"
        "signal.signal(signal.SIGINT, stop)\n"
        "print('args', sys.argv[1:], flush=True)\n"
        "while True: time.sleep(0.05)\n"
    )
    _fake_prefix(tmp_path, "pkg_a", {"node": body_ok, "dies": "import sys, time; time.sleep(0.5); sys.exit(3)"})
    _fake_prefix(tmp_path, "pkg_b", {"node": body_ok, "not_exec": ""})
    (tmp_path / "pkg_b" / "lib" / "pkg_b" / "not_exec").chmod(0o644)
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'pkg_a'}:{tmp_path / 'pkg_b'}")
    return tmp_path


def test_ros2_run_rule(fake_index: Path) -> None:
    assert find_executable("pkg_a", "node") == fake_index / "pkg_a" / "lib" / "pkg_a" / "node"
    assert list_executables("pkg_b") == ["node"]
    with pytest.raises(ExecutableNotFoundError, match="available: node"):
        find_executable("pkg_b", "not_exec")
    with pytest.raises(ExecutableNotFoundError, match="not found"):
        find_executable("nope", "node")
    cmd = command_for("pkg_a", "node", ["--ros-args", "-p", "x:=1"], prefix="nice -n 5")
    assert cmd[:3] == ["nice", "-n", "5"] and cmd[-3:] == ["--ros-args", "-p", "x:=1"]


def test_klsac_run_forwards_ros_args(fake_index: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "klsac_ros.run", "pkg_a", "dies", "--ros-args", "-p", "a:=b"],
        env=dict(os.environ, PYTHONPATH=str(ROOT / "src" / "klsac_ros")), capture_output=True, text=True, timeout=30,
    )
    assert out.returncode == 3
    missing = subprocess.run(
        [sys.executable, "-m", "klsac_ros.run", "pkg_a", "missing"],
        env=dict(os.environ, PYTHONPATH=str(ROOT / "src" / "klsac_ros")), capture_output=True, text=True, timeout=30,
    )
    assert missing.returncode == 1 and "available" in missing.stderr


def _profile(*keys: tuple[str, str, str]) -> Profile:
    return Profile("t", "", tuple(NodeSpec(k, p, e, parameters={"x": 1}) for k, p, e in keys))


def test_supervisor_stops_all_on_request(fake_index: Path) -> None:
    sup = Supervisor(_profile(("a", "pkg_a", "node"), ("b", "pkg_b", "node")), grace=3.0, output=None,
                     log_dir=fake_index / "logs")
    sup.start()
    time.sleep(1.0)
    assert sup.exited() == []
    codes = sup.shutdown()
    assert codes == {"a": 0, "b": 0}  # both handled SIGINT (rclpy's clean path)
    assert (fake_index / "events").read_text().count("stopped") == 2
    assert "x:=1" in (fake_index / "logs" / "a.log").read_text()


def test_supervisor_notices_a_dead_node(fake_index: Path) -> None:
    sup = Supervisor(_profile(("a", "pkg_a", "node"), ("d", "pkg_a", "dies")), grace=3.0, output=None)
    sup.start()
    dead = sup.wait(lambda: False)
    assert dead is not None and dead.spec.key == "d" and dead.returncode == 3
    codes = sup.shutdown()
    assert codes["a"] == 0 and codes["d"] == 3


def test_supervisor_escalates_to_kill(fake_index: Path) -> None:
    _fake_prefix(fake_index, "pkg_c", {"stubborn": "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
                                                   "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nwhile True: time.sleep(0.05)"})
    os.environ["AMENT_PREFIX_PATH"] += f":{fake_index / 'pkg_c'}"
    sup = Supervisor(_profile(("s", "pkg_c", "stubborn")), grace=0.5, output=None)
    sup.start()
    time.sleep(0.5)
    assert sup.shutdown() == {"s": -signal.SIGKILL}


def test_bringup_cli_ctrl_c(fake_index: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "nodes.yaml"
    cfg.write_text("nodes:\n  a: {package: pkg_a, executable: node}\n  b: {package: pkg_b, executable: node}\n"
                   "profiles:\n  p: {nodes: [a, b]}\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "klsac_ros.bringup", "--config", str(cfg), "--profile", "p"],
        env=dict(os.environ, PYTHONPATH=str(ROOT / "src" / "klsac_ros")), stdout=subprocess.PIPE, text=True,
    )
    try:
        time.sleep(2.5)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "[a] args" in out and "all nodes stopped: a=0, b=0" in out


def test_nodes_yaml_profiles_resolve() -> None:
    cfg = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"
    for name in ("sim", "sim_ground_truth", "sim_realtime", "sim_io", "real"):
        prof = load_profile(cfg, name)
        assert prof.nodes
        for spec in prof.nodes:
            assert all(f.is_file() for f in spec.params_files)
            assert spec.ros_args()[0] == "--ros-args"
    sim = load_profile(cfg, "sim", [("policy_node", "checkpoint", "/ckpt")])
    assert [n.key for n in sim.nodes] == ["sim_node", "object_localizer", "policy_node"]
    policy = sim.nodes[-1]
    assert policy.parameters["checkpoint"] == "/ckpt" and policy.parameters["mode"] == "lockstep"
    assert "-p" in policy.ros_args() and "checkpoint:=/ckpt" in policy.ros_args()
    # the keys alone, as the YAML lists them (demo --randomize asks before it builds overrides)
    assert profile_nodes(cfg, "sim") == ["sim_node", "object_localizer", "policy_node"]
    assert "sim_node" not in profile_nodes(cfg, "real")
    for bad in (load_profile, profile_nodes):
        with pytest.raises(ConfigError, match="no profile 'nope'"):
            bad(cfg, "nope")
    with pytest.raises(ConfigError):
        load_profile(cfg, "real", [("sim_node", "seed", 1)])


def test_param_value_formatting_and_overrides() -> None:
    assert format_param_value(True) == "true"
    assert format_param_value(0.5) == "0.5"
    assert format_param_value("ground_truth") == "ground_truth"
    assert format_param_value("true") == "'true'"
    assert format_param_value("") == "''"
    assert format_param_value([-1.0, 0.5]) == "[-1.0, 0.5]"
    assert parse_override("policy_node.dry_run:=true") == ("policy_node", "dry_run", True)
    assert parse_override("a.b:=[1, 2]") == ("a", "b", [1, 2])
    with pytest.raises(ConfigError):
        parse_override("nodot:=1")
