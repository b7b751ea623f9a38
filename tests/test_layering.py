"""Layering: the learning core sits at the bottom. ``klsac_core`` imports no ROS package and
no other project package (simulator, perception, the comparison harness, the nodes) nor
SB3, statically (any import statement, also inside functions) and at run time (importing
every module of it loads none of them)."""

from __future__ import annotations

import ast
import re
import runpy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "src" / "klsac_core" / "klsac_core"
BANNED = {
    "rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs", "builtin_interfaces",
    "diagnostic_msgs", "visualization_msgs", "std_srvs", "rosgraph_msgs", "klsac_interfaces",
    "rosidl_runtime_py", "rosidl_parser", "klsac_ros", "rosbags", "rosbag2_py", "launch",
    "launch_ros", "ament_index_python", "control_msgs", "tf2_ros", "tf2_msgs", "ur_msgs",
    # the packages above the core, and the baselines' library
    "ur5_sim_bridge", "perception", "klsac_bench", "stable_baselines3", "pybullet", "cv2",
}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_core_sources_import_no_ros_package() -> None:
    files = sorted(CORE.rglob("*.py"))
    assert files, "klsac_core has no sources"
    offenders = {str(f.relative_to(ROOT)): sorted(_imported_roots(f) & BANNED) for f in files}
    offenders = {k: v for k, v in offenders.items() if v}
    assert offenders == {}, f"klsac_core imports packages above it: {offenders}"


def test_importing_core_loads_no_ros_module() -> None:
    code = (
        "import sys, pkgutil, importlib, klsac_core\n"
        "for m in pkgutil.walk_packages(klsac_core.__path__, 'klsac_core.'):\n"
        "    importlib.import_module(m.name)\n"
        f"bad = sorted(n for n in sys.modules if n.split('.')[0] in {sorted(BANNED)!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        # the core alone on the path, plus the site-packages (numpy, torch, yaml, gymnasium)
        env={"PYTHONPATH": str(ROOT / "src" / "klsac_core"), "PATH": "/usr/bin:/bin"},
    )
    assert out.stdout.strip() == "", f"importing klsac_core loaded: {out.stdout.strip()}"


COMMON = ROOT / "src" / "klsac_common" / "klsac_common"
PROJECT = {"klsac_core", "klsac_bench", "klsac_ros", "ur5_sim_bridge", "perception", "klsac_interfaces", "ur_msgs",
           "tf2_msgs"}


def test_common_helpers_sit_below_every_node_package() -> None:
    """klsac_common imports no project package; ROS (rclpy, rcl_interfaces) only inside the
    functions that need a node, so importing it loads numpy alone."""
    files = sorted(COMMON.rglob("*.py"))
    assert files
    offenders = {str(f.relative_to(ROOT)): sorted(_imported_roots(f) & (PROJECT | BANNED - {"rclpy"}))
                 for f in files}
    assert {k: v for k, v in offenders.items() if v} == {}
    code = ("import sys, klsac_common.params, klsac_common.geometry, klsac_common.node_main\n"
            "print(','.join(sorted(n for n in sys.modules if n.split('.')[0] in ('rclpy', 'rcl_interfaces'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT / "src" / "klsac_common"), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == ""


def test_shared_helpers_have_one_home() -> None:
    """ParamSpec, the parameter declaration and the quaternion conversions are defined in
    klsac_common only (issue 14: they existed twice, with different field orders)."""
    shared = {"ParamSpec", "declare_parameters", "check_choices", "rotation_to_quaternion", "quaternion_to_rotation",
              "make_transform", "invert_transform", "run_node"}
    homes: dict[str, list[str]] = {}
    for f in sorted((ROOT / "src").rglob("*.py")):
        if "/build/" in str(f) or "/install/" in str(f):
            continue
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name in shared and node.col_offset == 0:
                homes.setdefault(node.name, []).append(str(f.relative_to(ROOT)))
    assert all(len(v) == 1 and v[0].startswith("src/klsac_common/") for v in homes.values()), homes
    assert set(homes) == shared


def _setup_arguments(setup_py: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The keyword arguments a package's ``setup.py`` gives ``setuptools.setup``, run from
    the package's folder as colcon runs it."""
    import setuptools

    given: dict[str, Any] = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: given.update(kwargs))
    monkeypatch.chdir(setup_py.parent)
    runpy.run_path(str(setup_py), run_name="__main__")
    return given


def _files_outside(package_dir: Path, given: dict[str, Any]) -> list[str]:
    """What ``setup()`` arguments take from outside ``package_dir``: data files, package
    folders, package-data patterns."""
    home = package_dir.resolve()
    sources = [f for _dest, files in given.get("data_files", []) for f in files]
    sources += list((given.get("package_dir") or {}).values())
    outside = [s for s in sources if not (home / s).resolve().is_relative_to(home)]
    outside += [pat for pats in (given.get("package_data") or {}).values() for pat in pats if ".." in Path(pat).parts]
    return outside


def test_setup_py_check_sees_a_file_from_outside_the_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "nodes.yaml").write_text("")
    pkg = tmp_path / "src" / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "setup.py").write_text(
        "from setuptools import setup\n"
        "setup(name='pkg', data_files=[('share/pkg/config', ['../../config/nodes.yaml', 'package.xml'])])\n")
    assert _files_outside(pkg, _setup_arguments(pkg / "setup.py", monkeypatch)) == ["../../config/nodes.yaml"]


@pytest.mark.parametrize("setup_py", sorted((ROOT / "src").glob("*/setup.py")), ids=lambda p: p.parent.name)
def test_packages_install_only_their_own_files(setup_py: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 14: each package installs its own files (a node's parameter YAML is installed by
    the package that owns the node), never a path out of the package."""
    given = _setup_arguments(setup_py, monkeypatch)
    assert given["name"] == setup_py.parent.name
    assert _files_outside(setup_py.parent, given) == []
    for _dest, files in given.get("data_files", []):
        assert all((setup_py.parent / f).is_file() for f in files), files


@pytest.mark.parametrize("cmake", sorted((ROOT / "src").glob("*/CMakeLists.txt")), ids=lambda p: p.parent.name)
def test_cmake_packages_name_no_path_out_of_the_package(cmake: Path) -> None:
    code = "\n".join(line.split("#", 1)[0] for line in cmake.read_text().splitlines())
    assert not re.search(r"\.\./|\.\.\\|\.\.\"|\.\.\)", code), cmake


NODE_MODULES = sorted(f for f in (ROOT / "src").glob("*/*/*_node.py") if "klsac_common" not in f.parts)


@pytest.mark.parametrize("module", NODE_MODULES, ids=lambda p: p.stem)
def test_every_node_enters_through_run_node(module: Path) -> None:
    """Issue 14: one node entry (klsac_common.node_main.run_node); no node has its own
    init/spin/shutdown sequence (trainer_node's final checkpoint is run_node's on_shutdown)."""
    tree = ast.parse(module.read_text(), filename=str(module))
    mains = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main"]
    assert len(mains) == 1, module
    calls = {c.func.id if isinstance(c.func, ast.Name) else getattr(c.func, "attr", "")
             for c in ast.walk(mains[0]) if isinstance(c, ast.Call)}
    assert "run_node" in calls and not calls & {"init", "spin", "try_shutdown", "signal"}, (module, calls)
