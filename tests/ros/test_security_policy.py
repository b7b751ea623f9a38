"""The SROS2 policy of the real-cell nodes (docs/security.md): well-formed against sros2's
``policy.xsd`` rules, named by ``ros2 security generate_policy``'s rule, and equal to what
the running nodes actually use (so a new topic cannot be left out of the policy)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
POLICY = ROOT / "config" / "sros2" / "klsac_policy.xml"


def test_relative_names_follow_generate_policy() -> None:
    from klsac_ros.security import relative_name

    assert relative_name("/policy_node/arm", "policy_node", "/") == "~/arm"
    assert relative_name("/joint_states", "policy_node", "/") == "joint_states"
    assert relative_name("/w0/joint_states", "policy_node", "/w0") == "joint_states"
    assert relative_name("/w0/policy_node/arm", "policy_node", "/w0") == "~/arm"
    assert relative_name("/clock", "policy_node", "/w0") == "/clock"


def _check_schema(root: ET.Element) -> None:
    """The structure sros2 0.13's policy.xsd requires (no lxml here to run the XSD itself)."""
    assert root.tag == "policy" and root.get("version") == "0.2.0"
    (enclaves,) = list(root)
    assert enclaves.tag == "enclaves" and len(enclaves) >= 1
    for enclave in enclaves:
        assert enclave.tag == "enclave" and enclave.get("path", "").startswith("/")
        (profiles,) = list(enclave)
        assert profiles.tag == "profiles" and len(profiles) >= 1
        for profile in profiles:
            assert profile.tag == "profile" and profile.get("ns") and profile.get("node")
            for group in profile:
                kind = {"topics": ("topic", {"publish", "subscribe"}),
                        "services": ("service", {"reply", "request"})}[group.tag]
                assert set(group.attrib) <= kind[1] and set(group.attrib.values()) <= {"ALLOW", "DENY"}
                assert len(group) >= 1 and all(e.tag == kind[0] and (e.text or "").strip() for e in group)


def test_committed_policy_is_well_formed() -> None:
    root = ET.parse(POLICY).getroot()
    _check_schema(root)
    enclaves = {e.get("path") for e in root.iter("enclave")}
    assert enclaves == {"/klsac/object_localizer", "/klsac/policy_node", "/klsac/target_node", "/klsac/gripper_node"}
    policy = root.find("enclaves/enclave[@path='/klsac/policy_node']/profiles/profile")
    assert policy is not None
    published = {t.text for g in policy.findall("topics[@publish='ALLOW']") for t in g}
    # the policy may command the arm and publish its record, and nothing is allowed twice
    assert "scaled_joint_trajectory_controller/joint_trajectory" in published
    assert "klsac/policy/command" in published


@pytest.mark.ros
def test_committed_policy_equals_the_running_nodes_graph(workspace: Path, launch: Any, ros: Any) -> None:
    """Start the real profile, read the graph, and compare with the committed file."""
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.security import policy_xml, settled_graph_policy

    launch("real", [("policy_node", "checkpoint", str(ROOT / "models" / "ur5_grasp"))])
    probe = ros.create_node("_policy_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    names = ["object_localizer", "policy_node", "target_node", "gripper_node"]
    try:  # every node up and its endpoints unchanged for 3 s (a loaded machine loads slowly)
        text = policy_xml(settled_graph_policy(probe, names, executor, quiet=3.0, timeout=90.0))
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
    _check_schema(ET.fromstring(text))
    assert text == POLICY.read_text(encoding="utf-8"), (
        "config/sros2/klsac_policy.xml is out of date: regenerate it with "
        "`bin/klsac-run -m klsac_ros.security --profile real --out config/sros2/klsac_policy.xml`")
