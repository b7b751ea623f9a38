"""The nodes' parameter YAMLs (``src/<package>/config/``, each in the package that owns the
node) agree with the parameter tables and with the env config, and ``nodes.yaml`` finds them
in the checkout and, on an installed system, in each package's share directory."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from klsac_ros.nodes_config import ConfigError, load_profile, profile_names, resolve_params_file
from klsac_ros.params import POLICY_PARAMETERS
from ur5_sim_bridge.envs.config import EnvConfig

ROOT = Path(__file__).resolve().parents[2]
NODES = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"
#: The packages whose node parameter files nodes.yaml names.
CONFIG_PACKAGES = ("klsac_ros", "ur5_sim_bridge", "perception")


def _params(package: str, name: str) -> dict:
    return yaml.safe_load((ROOT / "src" / package / "config" / name).read_text())["/**"]["ros__parameters"]


def _sim_parameters() -> tuple:
    from ur5_sim_bridge.sim_node import SIM_PARAMETERS  # needs the built klsac_interfaces

    return SIM_PARAMETERS


def test_node_yaml_keys_are_declared_with_the_right_types(workspace: Path) -> None:
    SIM_PARAMETERS = _sim_parameters()
    for package, file, table in (("klsac_ros", "policy_node.yaml", POLICY_PARAMETERS),
                                 ("ur5_sim_bridge", "sim_node.yaml", SIM_PARAMETERS)):
        specs = {s.name: s for s in table}
        for key, value in _params(package, file).items():
            assert key in specs, f"{file}: {key} is not a parameter"
            default = specs[key].default
            assert type(value) is type(default) or (isinstance(default, float) and isinstance(value, float)), key
            if specs[key].choices:
                assert value in specs[key].choices


def test_profiles_only_set_declared_parameters(workspace: Path) -> None:
    SIM_PARAMETERS = _sim_parameters()
    nodes = yaml.safe_load(NODES.read_text())
    tables = {"policy_node": POLICY_PARAMETERS, "sim_node": SIM_PARAMETERS}
    for prof in nodes["profiles"].values():
        for node, params in (prof.get("parameters") or {}).items():
            if node in tables:
                names = {s.name for s in tables[node]} | {"use_sim_time"}
                assert set(params) <= names, (node, set(params) - names)


def test_perception_yaml_matches_the_simulated_scene() -> None:
    p = _params("perception", "perception.yaml")
    cfg = EnvConfig()
    assert p["object_marker_id"] == cfg.object_marker_id
    assert p["object_marker_size_m"] == cfg.object_marker_size
    assert p["calibration_marker_id"] == cfg.calibration_marker_id
    assert p["calibration_marker_size_m"] == cfg.calibration_marker_size
    assert p["calibration_marker_pose"][:3] == list(cfg.calibration_marker_position)


def test_each_node_params_file_lives_in_the_package_of_the_node() -> None:
    """Issue 14: a node's parameter file has one home, the package that owns the node."""
    seen = set()
    for name in profile_names(NODES):
        for spec in load_profile(NODES, name).nodes:
            for f in spec.params_files:
                assert f.is_relative_to(ROOT / "src" / spec.package / "config"), (name, spec.key, f)
                seen.add(f.relative_to(ROOT / "src").as_posix())
    assert seen == {"ur5_sim_bridge/config/sim_node.yaml", "perception/config/perception.yaml",
                    "klsac_ros/config/policy_node.yaml", "klsac_ros/config/gripper_node.yaml"}


def _install(base: Path, merged: bool) -> dict[str, Path]:
    """A colcon install of the config packages' share folders: isolated (``<base>/<pkg>/share/
    <pkg>``, colcon's default, found through the ament index) or merged (``<base>/share/<pkg>``)."""
    shares = {}
    for pkg in CONFIG_PACKAGES:
        prefix = base if merged else base / pkg
        (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True, exist_ok=True)
        (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).write_text("")
        share = prefix / "share" / pkg
        shutil.copytree(ROOT / "src" / pkg / "config", share / "config")
        shutil.copy(ROOT / "src" / pkg / "package.xml", share / "package.xml")
        shares[pkg] = share
    return shares


@pytest.mark.parametrize("merged", [False, True], ids=["isolated", "merged"])
def test_installed_nodes_yaml_finds_each_file_in_its_package_share(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, merged: bool
) -> None:
    shares = _install(tmp_path / "install", merged)
    prefixes = [tmp_path / "install"] if merged else [tmp_path / "install" / p for p in CONFIG_PACKAGES]
    monkeypatch.setenv("AMENT_PREFIX_PATH", ":".join(str(p) for p in prefixes))
    installed = shares["klsac_ros"] / "config" / "nodes.yaml"
    for name in profile_names(installed):
        checkout = {s.key: s for s in load_profile(NODES, name).nodes}
        for spec in load_profile(installed, name).nodes:
            assert [f.relative_to(shares[spec.package]) for f in spec.params_files] == [
                f.relative_to(ROOT / "src" / spec.package) for f in checkout[spec.key].params_files]
            assert spec.parameters == checkout[spec.key].parameters


def test_package_params_file_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    with pytest.raises(ConfigError, match="no_such_pkg"):
        resolve_params_file("package://no_such_pkg/config/x.yaml", NODES)
    with pytest.raises(ConfigError, match="PACKAGE/PATH"):
        resolve_params_file("package://klsac_ros", NODES)
    assert resolve_params_file("policy_node.yaml", NODES) == NODES.parent / "policy_node.yaml"
