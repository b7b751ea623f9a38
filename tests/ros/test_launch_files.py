"""The launch files for real ROS installs (``launch`` is not installable here, so they are
checked statically: they parse, define generate_launch_description, and read the same
klsac_ros config/nodes.yaml profiles as ``klsac_ros bringup``; real.launch.py is also run against
stand-ins of the ``launch`` classes that record what they are given)."""

from __future__ import annotations

import ast
import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from klsac_ros.nodes_config import load_profile, parse_override

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "src" / "klsac_ros" / "launch"


@pytest.mark.parametrize(("name", "profile"), [("sim.launch.py", "sim"), ("real.launch.py", "real")])
def test_launch_file_structure(name: str, profile: str) -> None:
    tree = ast.parse((LAUNCH / name).read_text())
    funcs = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    text = (LAUNCH / name).read_text()
    assert "load_profile" in text and "nodes.yaml" in text and "Shutdown" in text
    assert load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", profile).nodes


def test_real_launch_uses_the_drivers_topics() -> None:
    text = (LAUNCH / "real.launch.py").read_text()
    assert "ur_robot_driver" in text and "ur_control.launch.py" in text and '"ur_type": "ur5"' in text
    assert "realsense2_camera" in text and '"align_depth.enable": "true"' in text
    assert '"publish_tf": "false"' in text  # object_localizer is the optical frame's one parent
    real = {n.key: n for n in load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", "real").nodes}
    # the place targets and the gripper (set_io) on a cell
    assert set(real) == {"object_localizer", "policy_node", "target_node", "gripper_node"}
    assert real["policy_node"].parameters["mode"] == "realtime"


def test_real_launch_starts_the_controller_the_policy_commands() -> None:
    """Issue 15 #4: the driver's initial_joint_controller follows command_interface, and each
    one's topic is the controller's own (ur_robot_driver controller names)."""
    from klsac_ros.params import POLICY_PARAMETERS, initial_joint_controller

    text = (LAUNCH / "real.launch.py").read_text()
    assert '"initial_joint_controller": initial_joint_controller(interface)' in text
    defaults = {p.name: p.default for p in POLICY_PARAMETERS}
    for interface, topic_param in (("trajectory", "trajectory_topic"), ("forward_position", "forward_topic")):
        controller = initial_joint_controller(interface)
        assert str(defaults[topic_param]).startswith(f"{controller}/")  # relative: /<controller>/... at the root
    with pytest.raises(ValueError, match="command_interface"):
        initial_joint_controller("none")


def test_real_launch_dry_run_reaches_every_node_that_moves_something(workspace: Path) -> None:
    """``dry_run:=true`` (the default) must hold the gripper too, not only the arm: every node
    of the real profile that declares a ``dry_run`` parameter gets the launch argument."""
    from klsac_ros.gripper_node import GRIPPER_PARAMETERS
    from klsac_ros.params import POLICY_PARAMETERS
    from klsac_ros.target_node import TARGET_PARAMETERS
    from perception.params import PARAMETERS as LOCALIZER_PARAMETERS

    tables = {"policy_node": POLICY_PARAMETERS, "gripper_node": GRIPPER_PARAMETERS,
              "target_node": TARGET_PARAMETERS, "object_localizer": LOCALIZER_PARAMETERS}
    real = {n.key for n in load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", "real").nodes}
    movers = {k for k in real if any(spec.name == "dry_run" for spec in tables[k])}
    tree = ast.parse((LAUNCH / "real.launch.py").read_text())
    overridden = {elt.elts[0].value for elt in ast.walk(tree)
                  if isinstance(elt, ast.Tuple) and len(elt.elts) == 3
                  and all(isinstance(e, ast.Constant) for e in elt.elts[:2]) and elt.elts[1].value == "dry_run"}
    assert movers == {"policy_node", "gripper_node"} and overridden == movers


class _Recorded:
    """Stand-in of a ``launch`` / ``launch_ros`` class: keeps its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context: dict[str, str]) -> str:
        return context[self.args[0]]


def _load_real_launch(monkeypatch: pytest.MonkeyPatch) -> tuple[types.ModuleType, dict[str, type]]:
    """real.launch.py imported with stand-ins for ``launch`` and ``launch_ros``."""
    classes: dict[str, type] = {}
    modules = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument", "IncludeLaunchDescription", "OpaqueFunction", "Shutdown"],
        "launch.conditions": ["IfCondition"],
        "launch.launch_description_sources": ["PythonLaunchDescriptionSource"],
        "launch.substitutions": ["LaunchConfiguration"],
        "launch_ros": [],
        "launch_ros.actions": ["Node"],
    }
    for name, members in modules.items():
        module = types.ModuleType(name)
        for member in members:
            cls = _LaunchConfiguration if member == "LaunchConfiguration" else type(member, (_Recorded,), {})
            classes[member] = cls
            setattr(module, member, cls)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("klsac_real_launch", LAUNCH / "real.launch.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "get_package_share_directory", lambda pkg: f"/opt/ros/jazzy/share/{pkg}")
    return module, classes


def test_camera_gripper_profiles_add_the_gripper_localizer_to_their_base_profile() -> None:
    """``sim_camera_gripper`` / ``real_camera_gripper`` (EnvConfig.observe_camera_gripper): the
    base profile's nodes and parameters plus ``gripper_localizer`` (object_localizer on the
    gripper's marker, as EnvConfig places it) and ``gripper_source: camera``."""
    from ur5_sim_bridge.envs import EnvConfig

    config = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"
    cfg = EnvConfig()
    for base, cam in (("sim", "sim_camera_gripper"), ("real", "real_camera_gripper")):
        b = {n.key: n for n in load_profile(config, base).nodes}
        c = {n.key: n for n in load_profile(config, cam).nodes}
        assert set(c) == set(b) | {"gripper_localizer"}
        assert dict(c["policy_node"].parameters) == {**dict(b["policy_node"].parameters), "gripper_source": "camera"}
        for key in set(b) - {"policy_node"}:
            assert dict(c[key].parameters) == dict(b[key].parameters), key
        g = dict(c["gripper_localizer"].parameters)
        assert c["gripper_localizer"].executable == "object_localizer" and c["gripper_localizer"].name
        assert g["object_marker_id"] == cfg.gripper_marker_id and g["object_marker_size_m"] == cfg.gripper_marker_size
        assert g["object_centre_offset_m"] == 0.0 and g["orientation_mode"] == "full"
        assert g["pose_topic"] == "klsac/gripper_pose" and g["publish_tf"] is False
        assert g.get("input_reliability") == dict(c["object_localizer"].parameters).get("input_reliability")


def test_real_launch_managed_argument_reaches_policy_node(monkeypatch: pytest.MonkeyPatch) -> None:
    """``managed:=true|false`` (default false) sets policy_node's ``managed`` parameter and
    nothing else; the nodes get exactly the parameters of the documented bring-up command
    ``bringup --profile real -o policy_node.managed:=...`` (with the launch's other values)."""
    module, classes = _load_real_launch(monkeypatch)
    declared = {a.args[0]: a.kwargs for a in module.generate_launch_description().args[0]
                if isinstance(a, classes["DeclareLaunchArgument"])}
    assert declared["managed"]["default_value"] == "false"
    assert declared["managed"]["choices"] == ["true", "false"] and declared["managed"]["description"]
    config = ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml"
    context = {name: kw.get("default_value") for name, kw in declared.items()}
    context |= {"robot_ip": "192.168.56.101", "checkpoint": "/cell/models/ur5_grasp", "config": str(config)}
    for managed in ("false", "true"):
        nodes = module._nodes({**context, "managed": managed})
        launched = {n.kwargs["executable"]: n.kwargs["parameters"][-1] for n in nodes}
        assert launched["policy_node"]["managed"] is (managed == "true")
        bringup = load_profile(config, "real", [parse_override(o) for o in (
            "policy_node.checkpoint:=/cell/models/ur5_grasp", "policy_node.command_interface:=trajectory",
            "policy_node.dry_run:=true", "gripper_node.dry_run:=true", f"policy_node.managed:={managed}")])
        assert launched == {spec.executable: dict(spec.parameters) for spec in bringup.nodes}
        assert all("managed" not in params for exe, params in launched.items() if exe != "policy_node")
