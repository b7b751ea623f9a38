"""klsac_core must stay free of ROS (rclpy and message packages)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import klsac_core

PKG_DIR = Path(klsac_core.__file__).parent
BANNED_PREFIXES = ("rclpy", "rosidl", "rosbag2", "launch", "ament_index_python", "builtin_interfaces",
                   "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs", "control_msgs")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def test_no_ros_imports_in_source() -> None:
    files = sorted(PKG_DIR.rglob("*.py"))
    assert files, "klsac_core sources not found"
    offenders = []
    for f in files:
        for name in _imports(f):
            top = name.split(".")[0]
            if top.startswith(BANNED_PREFIXES) or top.endswith(("_msgs", "_srvs", "_interfaces")):
                offenders.append(f"{f.name}: {name}")
    assert not offenders, f"ROS imports in klsac_core: {offenders}"


def test_importing_every_module_loads_no_ros() -> None:
    code = (
        "import sys, importlib, pkgutil, klsac_core\n"
        "for m in pkgutil.iter_modules(klsac_core.__path__):\n"
        "    importlib.import_module('klsac_core.' + m.name)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.split('.')[0].endswith('_msgs')]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(PKG_DIR.parent), "OPENBLAS_NUM_THREADS": "1",
                              "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == "", f"ROS modules loaded: {out.stdout}"
