"""The SROS2 policy of the real-cell nodes (docs/security.md): well-formed against sros2's
``policy.xsd`` rules, named by ``ros2 security generate_policy``'s rule, and equal to what
the running nodes actually use (so a new topic cannot be left out of the policy), with
``policy_node`` read both unmanaged and managed (configured): one file for either mode."""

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


def test_committed_policy_allows_a_managed_policy_node() -> None:
    """``policy_node managed:=true`` (a lifecycle node) runs in the same enclave: its lifecycle
    services and ``~/transition_event`` are allowed, and only for the policy node."""
    from klsac_ros.security import LIFECYCLE_SERVICES, LIFECYCLE_TOPICS

    root = ET.parse(POLICY).getroot()

    def allowed(node: str, group: str) -> set[str]:
        profile = root.find(f"enclaves/enclave[@path='/klsac/{node}']/profiles/profile")
        assert profile is not None
        return {e.text or "" for g in profile.findall(group) for e in g}

    assert set(LIFECYCLE_SERVICES) <= allowed("policy_node", "services[@reply='ALLOW']")
    assert set(LIFECYCLE_TOPICS) <= allowed("policy_node", "topics[@publish='ALLOW']")
    for node in ("object_localizer", "target_node", "gripper_node"):  # not lifecycle nodes
        assert not set(LIFECYCLE_SERVICES) & allowed(node, "services[@reply='ALLOW']"), node
        assert not set(LIFECYCLE_TOPICS) & allowed(node, "topics[@publish='ALLOW']"), node


def test_managed_copy_is_the_same_node_managed() -> None:
    """The generator's managed copy differs from the node only in name and ``managed``."""
    from klsac_ros.nodes_config import load_profile
    from klsac_ros.security import managed_copies

    real = load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", "real")
    prof, copies = managed_copies(real, ["policy_node"])
    assert copies == {"policy_node_managed": "policy_node"} and prof.nodes[:len(real.nodes)] == real.nodes
    (node,) = [s for s in real.nodes if s.key == "policy_node"]
    (copy,) = prof.nodes[len(real.nodes):]
    assert copy.name == "policy_node_managed" and dict(copy.parameters) == {**node.parameters, "managed": True}
    assert (copy.package, copy.executable, copy.params_files, copy.remappings) == (
        node.package, node.executable, node.params_files, node.remappings)
    assert "__node:=policy_node_managed" in copy.ros_args()
    with pytest.raises(ValueError, match="does not start"):
        managed_copies(real, ["sim_node"])


@pytest.mark.ros
def test_committed_policy_equals_the_running_nodes_graph(workspace: Path, ros: Any, tmp_path: Path) -> None:
    """Start the real profile and a managed copy of its policy_node, read the graph with the
    copy configured and then active (the way the generator does), and compare with the
    committed file."""
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile
    from klsac_ros.security import (
        LIFECYCLE_SERVICES,
        graph_policy,
        managed_copies,
        policy_xml,
        read_policy,
    )

    real = load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", "real",
                        [("policy_node", "checkpoint", str(ROOT / "models" / "ur5_grasp"))])
    names = [spec.name or spec.key for spec in real.nodes]
    assert names == ["object_localizer", "policy_node", "target_node", "gripper_node"]
    prof, copies = managed_copies(real, ["policy_node"])
    assert copies == {"policy_node_managed": "policy_node"}
    probe = ros.create_node("_policy_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    try:
        with Supervisor(prof, grace=3.0, output=None, log_dir=tmp_path) as sup:
            # every node up, the copy inactive and then active, each time the endpoints
            # unchanged for 3 s (a loaded machine loads slowly); the unmanaged node alone, for
            # the check below
            perms = read_policy(probe, executor, names, copies, quiet=3.0, timeout=90.0)
            unmanaged = graph_policy(probe, ["policy_node"])[("/", "policy_node")]
            assert sup.exited() == []
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
    # both modes were really read: the unmanaged node advertises no lifecycle, the managed one does
    assert not set(LIFECYCLE_SERVICES) & set(unmanaged[("service", "reply")])
    assert set(LIFECYCLE_SERVICES) <= set(perms[("/", "policy_node")][("service", "reply")])
    text = policy_xml(perms)
    _check_schema(ET.fromstring(text))
    assert text == POLICY.read_text(encoding="utf-8"), (
        "config/sros2/klsac_policy.xml is out of date: regenerate it with "
        "`bin/klsac-run -m klsac_ros.security --profile real --out config/sros2/klsac_policy.xml`")
