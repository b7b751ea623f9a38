"""config/*.yaml of the nodes agree with the parameter tables and with the env config."""

from __future__ import annotations

from pathlib import Path

import yaml

from klsac_ros.params import POLICY_PARAMETERS
from ur5_sim_bridge.envs.config import EnvConfig

ROOT = Path(__file__).resolve().parents[2]


def _params(name: str) -> dict:
    return yaml.safe_load((ROOT / "config" / name).read_text())["/**"]["ros__parameters"]


def _sim_parameters() -> tuple:
    from ur5_sim_bridge.sim_node import SIM_PARAMETERS  # needs the built klsac_interfaces

    return SIM_PARAMETERS


def test_node_yaml_keys_are_declared_with_the_right_types(workspace: Path) -> None:
    SIM_PARAMETERS = _sim_parameters()
    for file, table in (("policy_node.yaml", POLICY_PARAMETERS), ("sim_node.yaml", SIM_PARAMETERS)):
        specs = {s.name: s for s in table}
        for key, value in _params(file).items():
            assert key in specs, f"{file}: {key} is not a parameter"
            default = specs[key].default
            assert type(value) is type(default) or (isinstance(default, float) and isinstance(value, float)), key
            if specs[key].choices:
                assert value in specs[key].choices


def test_profiles_only_set_declared_parameters(workspace: Path) -> None:
    SIM_PARAMETERS = _sim_parameters()
    nodes = yaml.safe_load((ROOT / "config" / "nodes.yaml").read_text())
    tables = {"policy_node": POLICY_PARAMETERS, "sim_node": SIM_PARAMETERS}
    for prof in nodes["profiles"].values():
        for node, params in (prof.get("parameters") or {}).items():
            if node in tables:
                names = {s.name for s in tables[node]} | {"use_sim_time"}
                assert set(params) <= names, (node, set(params) - names)


def test_perception_yaml_matches_the_simulated_scene() -> None:
    p = _params("perception.yaml")
    cfg = EnvConfig()
    assert p["object_marker_id"] == cfg.object_marker_id
    assert p["object_marker_size_m"] == cfg.object_marker_size
    assert p["calibration_marker_id"] == cfg.calibration_marker_id
    assert p["calibration_marker_size_m"] == cfg.calibration_marker_size
    assert p["calibration_marker_pose"][:3] == list(cfg.calibration_marker_position)
