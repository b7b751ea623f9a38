"""Fixtures of the ROS node tests.

* ``workspace``: the colcon install base (``ros2_ws/install``), rebuilt for the packages
  whose installed Python sources differ from ``src/`` (plain, non-symlink install), then
  activated in this process (:func:`klsac_ros.workspace.activate`) so the tests can import
  ``klsac_interfaces`` and start nodes by the ``ros2 run`` rule.
* ``domain_id``: a random ``ROS_DOMAIN_ID`` per test module, discovery limited to
  localhost, so parallel test runs (and other developers' graphs) never see each other.
* ``launch``: starts nodes of a profile of klsac_ros's ``config/nodes.yaml`` as processes with the
  bring-up supervisor; every process is stopped when the test ends, whatever happens.
"""

from __future__ import annotations

import filecmp
import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from ros_domains import domain_id as _draw_domain_id

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / "ros2_ws" / "install"
VENV = ROOT / ".venv"
PACKAGES = ("klsac_cmake", "klsac_interfaces", "ur_msgs", "tf2_msgs", "klsac_common", "klsac_core", "klsac_bench", "ur5_sim_bridge", "perception", "klsac_ros")
CONFIG = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"


def _stale(pkg: str) -> bool:
    if not (INSTALL / pkg / "share" / "ament_index").is_dir():
        return True
    src = ROOT / "src" / pkg / pkg
    if not src.is_dir():  # interface package: the installed share/ has copies of the .msg/.srv
        for path in [*(ROOT / "src" / pkg).glob("msg/*.msg"), *(ROOT / "src" / pkg).glob("srv/*.srv"),
                     *(ROOT / "src" / pkg).glob("action/*.action")]:
            installed = INSTALL / pkg / "share" / pkg / path.parent.name / path.name
            if not installed.is_file() or not filecmp.cmp(path, installed, shallow=False):
                return True
        return False
    site = next(iter((INSTALL / pkg / "lib").glob("python3*/site-packages")), None)
    if site is None:
        return True
    for path in src.rglob("*.py"):
        installed = site / pkg / path.relative_to(src)
        if not installed.is_file() or not filecmp.cmp(path, installed, shallow=False):
            return True
    return False


@pytest.fixture(scope="session")
def workspace() -> Path:
    """Build (if needed) and activate the colcon workspace."""
    from klsac_ros.workspace import activate

    stale = [p for p in PACKAGES if _stale(p)]
    if stale:
        env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), PATH=f"{VENV / 'bin'}:{os.environ.get('PATH', '')}")
        cmd = [
            str(VENV / "bin" / "colcon"), "build", "--base-paths", "src", "--build-base", "ros2_ws/build",
            "--install-base", "ros2_ws/install", "--packages-select", *stale,
        ]
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
        if proc.returncode != 0:
            pytest.fail(f"colcon build of {stale} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    activate(INSTALL, VENV)
    os.environ["KLSAC_REPO_ROOT"] = str(ROOT)
    return INSTALL


@pytest.fixture(scope="module")
def domain_id(workspace: Path) -> Iterator[int]:
    """A random ROS domain for this module (also exported for child processes)."""
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    did = _draw_domain_id(110, 200)
    os.environ["ROS_DOMAIN_ID"] = str(did)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield did
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def ros(domain_id: int) -> Iterator[Any]:
    """rclpy initialised in this process on the module's domain."""
    import rclpy

    rclpy.init(domain_id=domain_id)
    yield rclpy
    rclpy.try_shutdown()


def _launcher(log_root: Path) -> tuple[Callable[..., Any], list[Any]]:
    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile

    started: list[Any] = []

    def _launch(profile: str, overrides: list[tuple[str, str, Any]] | None = None,
                only: list[str] | None = None) -> Any:
        prof = load_profile(CONFIG, profile, overrides or [], only)
        sup = Supervisor(prof, grace=3.0, output=None, log_dir=log_root / f"logs{len(started)}")
        started.append(sup)
        sup.start()
        return sup

    return _launch, started


@pytest.fixture
def launch(domain_id: int, tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """``launch(profile, overrides=[...], only=[...])`` -> started Supervisor (stopped at teardown)."""
    fn, started = _launcher(tmp_path)
    yield fn
    for sup in started:
        sup.shutdown()


@pytest.fixture(scope="module")
def launch_module(domain_id: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[..., Any]]:
    """:func:`launch` whose nodes live for the whole test module."""
    fn, started = _launcher(tmp_path_factory.mktemp("nodes"))
    yield fn
    for sup in started:
        sup.shutdown()
