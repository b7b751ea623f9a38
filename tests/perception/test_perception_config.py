"""Parameter table and YAML files agree; the workcell file matches the simulator."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from perception_testutils import ROOT, add_sim_path

from klsac_common.geometry import pose_to_transform
from perception.params import DYNAMIC, PARAMETERS

PACKAGE_YAML = ROOT / "src" / "perception" / "config" / "object_localizer.yaml"
WORKCELL_YAML = ROOT / "src" / "perception" / "config" / "perception.yaml"
SPECS = {p.name: p for p in PARAMETERS}


def _params(path: Path) -> dict:
    data = yaml.safe_load(path.read_text())
    return data["/**"]["ros__parameters"]


def _same_type(value: object, default: object) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, float)  # ROS rejects an int literal for a double parameter
    if isinstance(default, list):
        return isinstance(value, list) and all(isinstance(v, float) for v in value)
    return isinstance(value, type(default))


@pytest.mark.parametrize("path", [PACKAGE_YAML, WORKCELL_YAML], ids=["package", "workcell"])
def test_yaml_keys_and_types(path: Path) -> None:
    params = _params(path)
    unknown = set(params) - set(SPECS)
    assert not unknown, f"{path.name}: unknown parameters {sorted(unknown)}"
    for name, value in params.items():
        spec = SPECS[name]
        assert _same_type(value, spec.default), f"{name}: {value!r} vs default {spec.default!r}"
        if spec.choices:
            assert value in spec.choices
        if spec.range is not None:
            assert spec.range[0] <= value <= spec.range[1], name
        if isinstance(value, list):
            pose_to_transform(value)


def test_package_yaml_lists_every_parameter_with_its_default() -> None:
    params = _params(PACKAGE_YAML)
    assert set(params) == set(SPECS)
    for name, value in params.items():
        if name != "calibration_marker_pose":
            assert value == SPECS[name].default, name


def test_dynamic_parameters() -> None:
    assert set(DYNAMIC) == {"recalibrate", "recalibration_period_s"}


def test_workcell_yaml_matches_simulator() -> None:
    add_sim_path()
    envs = pytest.importorskip("ur5_sim_bridge.envs")
    cfg = envs.load_env_config(ROOT / "src" / "ur5_sim_bridge" / "config" / "ur5_env.yaml")
    p = _params(WORKCELL_YAML)
    assert p["aruco_dictionary"] == cfg.aruco_dictionary
    assert p["object_marker_id"] == cfg.object_marker_id
    assert p["object_marker_size_m"] == pytest.approx(cfg.object_marker_size)
    assert p["object_size_m"] == pytest.approx(cfg.object_size)
    assert p["object_centre_offset_m"] == pytest.approx(cfg.object_size / 2)
    assert p["calibration_marker_id"] == cfg.calibration_marker_id
    assert p["calibration_marker_size_m"] == pytest.approx(cfg.calibration_marker_size)
    T = pose_to_transform(p["calibration_marker_pose"])
    np.testing.assert_allclose(T[:3, 3], cfg.calibration_marker_position, atol=1e-9)
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(cfg.calibration_marker_yaw)
    from ur5_sim_bridge.envs.camera import look_at

    T_cam = look_at(cfg.camera_eye, cfg.camera_target, cfg.camera_up)
    np.testing.assert_allclose(pose_to_transform(p["camera_extrinsic"]), T_cam, atol=1e-5)


def test_library_modules_do_not_import_ros() -> None:
    """Only object_localizer_node may import rclpy / message packages."""
    import subprocess
    import sys

    code = (
        "import sys, importlib\n"
        "for m in ('aruco','conversions','errors','localization','params','status','sync',"
        "'synthetic'):\n"
        "    importlib.import_module('perception.' + m)\n"
        "print(sorted(n for n in sys.modules if n.split('.')[0] in "
        "('rclpy','sensor_msgs','geometry_msgs','diagnostic_msgs','visualization_msgs')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": os.pathsep.join(str(ROOT / "src" / p) for p in ("perception", "klsac_common")),
                              "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip().splitlines()[-1] == "[]"
