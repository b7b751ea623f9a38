"""SROS2 access-control policy of the nodes, generated from the live ROS graph.

``python -m klsac_ros.security --profile real --out config/sros2/klsac_policy.xml`` starts
the nodes of a ``config/nodes.yaml`` profile on a private DDS domain, reads every node's
publishers, subscriptions, services and clients from the graph, and writes an SROS2 policy
(the ``policy.xsd`` format of sros2 0.13, ROS 2 Jazzy): one enclave per node,
``/klsac/<node>``, allowing exactly what the node uses. Names are written the way
``ros2 security generate_policy`` writes them: ``~/x`` for the node's private names,
relative to the node's namespace otherwise. On the cell the file is the input of

    ros2 security create_permission KEYSTORE /klsac/policy_node config/sros2/klsac_policy.xml

(docs/security.md walks through the keystore, the enclaves and the driver's side).

This machine cannot run DDS security: the Fast DDS of the ROS 2 wheels is built without
the security plugins (no ``builtin.PKI-DH`` in ``libfastrtps``), so the policy is
generated and checked here, and enforced only on a ROS install with security support.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ENCLAVE_PREFIX", "POLICY_VERSION", "graph_policy", "main", "policy_xml", "relative_name"]

#: ``policy version`` of sros2's ``policy.xsd`` (sros2 0.13.0, Jazzy).
POLICY_VERSION = "0.2.0"
#: Enclave of node ``n``: ``/klsac/n`` (``--ros-args --enclave /klsac/n`` on the cell).
ENCLAVE_PREFIX = "/klsac"

# (element, rule attribute) per graph query, in the order they are written
_KINDS = (
    ("topic", "subscribe", "get_subscriber_names_and_types_by_node"),
    ("topic", "publish", "get_publisher_names_and_types_by_node"),
    ("service", "reply", "get_service_names_and_types_by_node"),
    ("service", "request", "get_client_names_and_types_by_node"),
)


def relative_name(fqn: str, node: str, ns: str) -> str:
    """A fully qualified topic/service name as a policy expression for node ``ns/node``:
    ``~/x`` under the node's own name, relative to ``ns`` below it, else absolute (the
    rule of ``ros2 security generate_policy``)."""
    node_fqn = ns.rstrip("/") + "/" + node
    if fqn.startswith(node_fqn + "/"):
        return "~" + fqn[len(node_fqn):]
    prefix = ns.rstrip("/") + "/"
    if fqn.startswith(prefix):
        return fqn[len(prefix):]
    return fqn


def policy_xml(permissions: dict[tuple[str, str], dict[tuple[str, str], list[str]]]) -> str:
    """The policy document of ``{(ns, node): {(element, rule): [expressions]}}``, sorted so
    that the same graph always gives the same bytes."""
    policy = ET.Element("policy", version=POLICY_VERSION)
    enclaves = ET.SubElement(policy, "enclaves")
    for (ns, node) in sorted(permissions):
        enclave = ET.SubElement(enclaves, "enclave", path=f"{ENCLAVE_PREFIX}/{node}")
        profile = ET.SubElement(ET.SubElement(enclave, "profiles"), "profile", ns=ns, node=node)
        for element, rule, _query in _KINDS:
            names = sorted(set(permissions[(ns, node)].get((element, rule), [])))
            if not names:
                continue
            group = ET.SubElement(profile, f"{element}s", {rule: "ALLOW"})
            for name in names:
                ET.SubElement(group, element).text = name
    ET.indent(policy, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(policy, encoding="unicode") + "\n"


def graph_policy(node: Any, nodes: Iterable[str]) -> dict[tuple[str, str], dict[tuple[str, str], list[str]]]:
    """Permissions of the named nodes as the graph seen by rclpy ``node`` shows them.

    Raises:
        LookupError: a named node is not in the graph.
    """
    wanted = set(nodes)
    present = {name: ns for name, ns in node.get_node_names_and_namespaces() if name in wanted}
    missing = sorted(wanted - set(present))
    if missing:
        raise LookupError(f"nodes not in the graph: {missing}")
    out: dict[tuple[str, str], dict[tuple[str, str], list[str]]] = {}
    for name, ns in present.items():
        perms: dict[tuple[str, str], list[str]] = {}
        for element, rule, query in _KINDS:
            found = getattr(node, query)(name, ns)
            perms[(element, rule)] = [relative_name(fqn, name, ns) for fqn, _types in found]
        out[(ns, name)] = perms
    return out


def settled_graph_policy(node: Any, nodes: Sequence[str], executor: Any, quiet: float = 3.0,
                         timeout: float = 60.0) -> dict[tuple[str, str], dict[tuple[str, str], list[str]]]:
    """:func:`graph_policy` once every named node is in the graph and the result has not
    changed for ``quiet`` seconds: a node's name is in the graph as soon as it exists, its
    endpoints only once it has loaded what it needs (a checkpoint on a loaded machine can
    take several seconds).

    Raises:
        RuntimeError: the nodes did not come up, or the graph kept changing, for ``timeout`` s.
    """
    deadline = time.monotonic() + timeout
    wanted = set(nodes)
    last: Any = None
    since = time.monotonic()
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        if not wanted <= {n for n, _ in node.get_node_names_and_namespaces()}:
            continue
        now = graph_policy(node, nodes)
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet:
            return now
    raise RuntimeError(f"the graph of {sorted(wanted)} did not settle in {timeout:.0f} s")


def generate(profile: str, config: Path, overrides: Sequence[tuple[str, str, Any]] = (), settle: float = 3.0,
             timeout: float = 60.0) -> str:
    """Start ``profile``'s nodes on a private domain (``overrides``: ``(node, parameter,
    value)``, e.g. the policy's checkpoint) and return their policy document.

    Raises:
        LookupError / RuntimeError: a node did not come up or exited.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile

    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(201, 230))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prof = load_profile(config, profile, list(overrides), None)
    names = [spec.name or spec.key for spec in prof.nodes]  # the node names (keys are the default names)
    with Supervisor(prof, grace=3.0, output=None) as sup:
        rclpy.init()
        try:
            probe = rclpy.create_node("_klsac_policy_probe")
            executor = SingleThreadedExecutor()
            executor.add_node(probe)

            perms = settled_graph_policy(probe, names, executor, settle, timeout)
            if sup.exited():
                raise RuntimeError(f"a node exited: {[p.spec.key for p in sup.exited()]}")
            return policy_xml(perms)
        finally:
            rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m klsac_ros.security``."""
    from klsac_ros.bringup import default_config_path

    parser = argparse.ArgumentParser(prog="python -m klsac_ros.security", description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="real", help="config/nodes.yaml profile (default: real)")
    parser.add_argument("--config", type=Path, default=None, help="nodes.yaml (default: the repository's)")
    parser.add_argument("--out", type=Path, required=True, help="policy file to write (atomically)")
    parser.add_argument("--checkpoint", default=None,
                        help="policy_node checkpoint (the nodes must run to show their endpoints; "
                        "default: the shipped models/ur5_grasp)")
    args = parser.parse_args(argv)
    config = args.config or default_config_path()
    checkpoint = args.checkpoint or str(config.resolve().parent.parent / "models" / "ur5_grasp")
    try:
        text = generate(args.profile, config, [("policy_node", "checkpoint", checkpoint)])
    except (LookupError, RuntimeError, ValueError) as err:
        print(f"klsac_ros.security: error: {err}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(args.out.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
