"""SROS2 access-control policy of the nodes, generated from the live ROS graph.

``python -m klsac_ros.security --profile real --out config/sros2/klsac_policy.xml`` starts
the nodes of a profile of klsac_ros's ``config/nodes.yaml`` on a private DDS domain, reads
every node's publishers, subscriptions, services and clients from the graph, and writes an SROS2 policy
(the ``policy.xsd`` format of sros2 0.13, ROS 2 Jazzy): one enclave per node,
``/klsac/<node>``, allowing exactly what the node uses. Names are written the way
``ros2 security generate_policy`` writes them: ``~/x`` for the node's private names,
relative to the node's namespace otherwise. On the cell the file is the input of

    ros2 security create_permission KEYSTORE /klsac/policy_node config/sros2/klsac_policy.xml

(docs/security.md walks through the keystore, the enclaves and the driver's side).

A node that can run managed (``policy_node managed:=true``, a ROS 2 lifecycle node) is read
in both modes, and its enclave allows the union: one policy file for the cell whichever
mode the node is started in (it is the same node, the same enclave). A managed node adds
the lifecycle services (:data:`LIFECYCLE_SERVICES`) and ``~/transition_event`` at once,
but its subscriptions and publishers only at ``configure``: the generator runs a managed
copy of the node next to the unmanaged one (named ``<name>_managed``, so the two can share
one graph and one start-up), takes it through ``configure`` and then ``activate`` with
``change_state``, reads the settled graph in each of the two states and folds the copy's
permissions into the node's own (:func:`managed_copies`, :func:`read_policy`).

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
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from klsac_ros.nodes_config import Profile

__all__ = [
    "ENCLAVE_PREFIX",
    "LIFECYCLE_SERVICES",
    "LIFECYCLE_TOPICS",
    "MANAGED_SUFFIX",
    "POLICY_VERSION",
    "READ_TRANSITIONS",
    "graph_policy",
    "main",
    "managed_copies",
    "policy_xml",
    "read_policy",
    "relative_name",
    "settled_graph_policy",
    "transition_nodes",
]

#: ``policy version`` of sros2's ``policy.xsd`` (sros2 0.13.0, Jazzy).
POLICY_VERSION = "0.2.0"
#: Enclave of node ``n``: ``/klsac/n`` (``--ros-args --enclave /klsac/n`` on the cell).
ENCLAVE_PREFIX = "/klsac"
#: What a managed (lifecycle) node serves from its start: rcl_lifecycle's communication
#: interface, made by rclpy's ``LifecycleNodeMixin`` (``enable_communication_interface``).
LIFECYCLE_SERVICES = ("~/change_state", "~/get_available_states", "~/get_available_transitions",
                      "~/get_state", "~/get_transition_graph")
#: ... and publishes (lifecycle_msgs/TransitionEvent on every transition).
LIFECYCLE_TOPICS = ("~/transition_event",)
#: Name suffix of the managed copy of a node while its graph is read (:func:`managed_copies`).
MANAGED_SUFFIX = "_managed"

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


def managed_copies(profile: Profile, keys: Sequence[str]) -> tuple[Profile, dict[str, str]]:
    """``profile`` plus, for each node key in ``keys``, a copy of that node with ``managed:
    true`` named ``<name>_managed`` (same namespace, parameters and remappings otherwise).

    Returns:
        The extended profile and ``{copy's node name: node name}`` (for :func:`read_policy`).

    Raises:
        ValueError: a key is not a node of the profile.
    """
    from dataclasses import replace

    from klsac_ros.nodes_config import Profile

    specs = {spec.key: spec for spec in profile.nodes}
    unknown = [k for k in keys if k not in specs]
    if unknown:
        raise ValueError(f"profile {profile.name!r} does not start {unknown}")
    copies: dict[str, str] = {}
    extra = []
    for key in keys:
        spec = specs[key]
        name = spec.name or spec.key  # the node names (keys are the default names)
        copy = name + MANAGED_SUFFIX
        extra.append(replace(spec, key=key + MANAGED_SUFFIX, name=copy, parameters={**spec.parameters, "managed": True}))
        copies[copy] = name
    return Profile(profile.name, profile.description, (*profile.nodes, *extra)), copies


def transition_nodes(node: Any, executor: Any, names: Iterable[str], transition: str = "configure",
                     timeout: float = 60.0) -> None:
    """Take each named managed node through the lifecycle ``transition`` (a label:
    ``configure``, ``activate``, ...) with ``<ns>/<name>/change_state``, as ``ros2
    lifecycle set NAME TRANSITION`` does, with rclpy ``node`` spun by ``executor``.

    Raises:
        RuntimeError: a node or its service did not appear, or refused the transition (its
            log says why, e.g. a bad checkpoint), within ``timeout`` s.
    """
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    transition_id = getattr(Transition, f"TRANSITION_{transition.upper()}")
    deadline = time.monotonic() + timeout

    def spin_until(cond: Any, what: str) -> None:
        while not cond():
            if time.monotonic() > deadline:
                raise RuntimeError(f"{what} in {timeout:.0f} s")
            executor.spin_once(timeout_sec=0.1)

    def namespace(name: str) -> str | None:
        return dict(node.get_node_names_and_namespaces()).get(name)

    for name in names:
        spin_until(lambda n=name: namespace(n) is not None, f"node {name} did not appear")
        ns = str(namespace(name))
        client = node.create_client(ChangeState, f"{ns.rstrip('/')}/{name}/change_state")
        try:
            spin_until(client.service_is_ready, f"{client.srv_name} did not appear (not a managed node?)")
            future = client.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
            spin_until(future.done, f"{client.srv_name}: no answer")
            if not future.result().success:
                raise RuntimeError(f"{name} refused {transition} (see its log: a bad checkpoint?)")
        finally:
            node.destroy_client(client)


#: The lifecycle states a managed copy is read in, by the transitions that reach them:
#: inactive (configure made the subscriptions and publishers) and active (what it runs in).
READ_TRANSITIONS = ("configure", "activate")


def read_policy(node: Any, executor: Any, names: Sequence[str], copies: Mapping[str, str] | None = None,
                quiet: float = 3.0, timeout: float = 60.0,
                transitions: Sequence[str] = READ_TRANSITIONS) -> dict[tuple[str, str], dict[tuple[str, str], list[str]]]:
    """Permissions of the running nodes ``names`` plus their managed ``copies`` (``{copy:
    node}``, :func:`managed_copies`): the copies are taken through each of ``transitions``
    in turn and the graph is read once it has settled after each one
    (:func:`settled_graph_policy`); the union of the reads, with each copy's permissions
    merged into its node's.

    Raises:
        RuntimeError / LookupError: a node did not come up, refused a transition, or the
            graph kept changing, within ``timeout`` s in all.
    """
    copies = dict(copies or {})
    deadline = time.monotonic() + timeout
    reads = []
    for transition in transitions if copies else ():
        transition_nodes(node, executor, copies, transition, max(1.0, deadline - time.monotonic()))
        reads.append(settled_graph_policy(node, [*names, *copies], executor, quiet,
                                          max(1.0, deadline - time.monotonic())))
    if not reads:
        reads.append(settled_graph_policy(node, names, executor, quiet, timeout))
    perms: dict[tuple[str, str], dict[tuple[str, str], list[str]]] = {}
    for read in reads:
        for (ns, name), found in read.items():
            into = perms.setdefault((ns, copies.get(name, name)), {})
            for kind, exprs in found.items():
                into[kind] = sorted({*into.get(kind, []), *exprs})
    return perms


def generate(profile: str, config: Path, overrides: Sequence[tuple[str, str, Any]] = (), settle: float = 3.0,
             timeout: float = 90.0, managed: Sequence[str] = ()) -> str:
    """Start ``profile``'s nodes on a private domain (``overrides``: ``(node, parameter,
    value)``, e.g. the policy's checkpoint) and return their policy document; each node key
    in ``managed`` is read unmanaged and managed (configured), and allowed both.

    Raises:
        LookupError / RuntimeError / ValueError: a node did not come up, exited, or refused
            configure; a ``managed`` key is not in the profile.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.bringup import Supervisor
    from klsac_ros.nodes_config import load_profile

    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(201, 230))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prof = load_profile(config, profile, list(overrides), None)
    names = [spec.name or spec.key for spec in prof.nodes]  # the node names (keys are the default names)
    prof, copies = managed_copies(prof, managed)
    with Supervisor(prof, grace=3.0, output=None) as sup:
        rclpy.init()
        try:
            probe = rclpy.create_node("_klsac_policy_probe")
            executor = SingleThreadedExecutor()
            executor.add_node(probe)

            perms = read_policy(probe, executor, names, copies, settle, timeout)
            if sup.exited():
                raise RuntimeError(f"a node exited: {[p.spec.key for p in sup.exited()]}")
            return policy_xml(perms)
        finally:
            rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m klsac_ros.security``."""
    from klsac_ros.bringup import default_config_path, repo_root

    parser = argparse.ArgumentParser(prog="python -m klsac_ros.security", description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="real", help="nodes.yaml profile (default: real)")
    parser.add_argument("--config", type=Path, default=None, help="nodes.yaml (default: the repository's)")
    parser.add_argument("--out", type=Path, required=True, help="policy file to write (atomically)")
    parser.add_argument("--checkpoint", default=None,
                        help="policy_node checkpoint (the nodes must run to show their endpoints; "
                        "default: the shipped models/ur5_grasp)")
    parser.add_argument("--managed", nargs="*", default=None, metavar="NODE",
                        help="nodes also read as managed (lifecycle) nodes, configured and activated, and allowed both ways "
                        "(default: policy_node if the profile starts it; --managed alone: none)")
    args = parser.parse_args(argv)
    config = args.config or default_config_path()
    checkpoint = args.checkpoint or str(repo_root(config) / "models" / "ur5_grasp")
    try:
        if args.managed is None:
            from klsac_ros.nodes_config import load_profile

            keys = {spec.key for spec in load_profile(config, args.profile).nodes}
            args.managed = [k for k in ("policy_node",) if k in keys]
        text = generate(args.profile, config, [("policy_node", "checkpoint", checkpoint)], managed=args.managed)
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
