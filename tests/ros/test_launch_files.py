"""The launch files for real ROS installs (``launch`` is not installable here, so they are
checked statically: they parse, define generate_launch_description, and read the same
config/nodes.yaml profiles as ``klsac_ros bringup``)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from klsac_ros.nodes_config import load_profile

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "src" / "klsac_ros" / "launch"


@pytest.mark.parametrize(("name", "profile"), [("sim.launch.py", "sim"), ("real.launch.py", "real")])
def test_launch_file_structure(name: str, profile: str) -> None:
    tree = ast.parse((LAUNCH / name).read_text())
    funcs = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    text = (LAUNCH / name).read_text()
    assert "load_profile" in text and "nodes.yaml" in text and "Shutdown" in text
    assert load_profile(ROOT / "config" / "nodes.yaml", profile).nodes


def test_real_launch_uses_the_drivers_topics() -> None:
    text = (LAUNCH / "real.launch.py").read_text()
    assert "ur_robot_driver" in text and "ur_control.launch.py" in text and '"ur_type": "ur5"' in text
    assert "realsense2_camera" in text and '"align_depth.enable": "true"' in text
    real = {n.key: n for n in load_profile(ROOT / "config" / "nodes.yaml", "real").nodes}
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
    real = {n.key for n in load_profile(ROOT / "config" / "nodes.yaml", "real").nodes}
    movers = {k for k in real if any(spec.name == "dry_run" for spec in tables[k])}
    tree = ast.parse((LAUNCH / "real.launch.py").read_text())
    overridden = {elt.elts[0].value for elt in ast.walk(tree)
                  if isinstance(elt, ast.Tuple) and len(elt.elts) == 3
                  and all(isinstance(e, ast.Constant) for e in elt.elts[:2]) and elt.elts[1].value == "dry_run"}
    assert movers == {"policy_node", "gripper_node"} and overridden == movers
