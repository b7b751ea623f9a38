"""The node graph of a bring-up, read from ``config/nodes.yaml`` (pure, no ROS).

One YAML file describes which nodes a bring-up starts and with which parameters. Both
``klsac_ros bringup`` (pure-Python supervisor, works here) and the launch files in
``launch/`` (real ROS installs) read it through :func:`load_profile`, so the two start the
same nodes with the same parameters and topic names.

Layout::

    nodes:                       # every node that a profile may start
      policy_node:
        package: klsac_ros
        executable: policy_node
        name: policy_node        # optional node-name override (__node:=)
        params_files: [policy_node.yaml]     # relative to the YAML file's folder
        parameters: {mode: lockstep}         # inline overrides, after params_files
        remappings: {/from: /to}
    profiles:
      sim:
        description: ...
        nodes: [sim_node, object_localizer, policy_node]
        params_files:            # per-node extra parameter files for this profile
          object_localizer: [perception_sim.yaml]
        parameters:              # per-node overrides for this profile
          policy_node: {object_source: perception}

Parameter precedence (lowest first): node ``params_files``, profile ``params_files``, node
``parameters``, profile ``parameters``, then overrides given on the command line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ConfigError",
    "NodeSpec",
    "Profile",
    "format_param_value",
    "load_profile",
    "parse_override",
    "profile_names",
]


class ConfigError(ValueError):
    """``nodes.yaml`` is malformed or names an unknown node/profile."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of a bring-up.

    Attributes:
        key: the node's key in ``nodes:`` (also used as its log prefix).
        package: ament package holding the executable.
        executable: executable name in ``<prefix>/lib/<package>/``.
        name: node name override ('' keeps the node's own name).
        params_files: absolute paths of ROS parameter YAML files (``/**: ros__parameters``).
        parameters: inline parameter overrides (after the files).
        remappings: topic/service remappings ``from -> to``.
    """

    key: str
    package: str
    executable: str
    name: str = ""
    params_files: tuple[Path, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remappings: Mapping[str, str] = field(default_factory=dict)

    def ros_args(self) -> list[str]:
        """``--ros-args`` tail that applies the name, files, parameters and remappings."""
        args = ["--ros-args"]
        if self.name:
            args += ["-r", f"__node:={self.name}"]
        for path in self.params_files:
            args += ["--params-file", str(path)]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={format_param_value(value)}"]
        for src, dst in self.remappings.items():
            args += ["-r", f"{src}:={dst}"]
        return args


@dataclass(frozen=True)
class Profile:
    """A named set of nodes (``profiles:`` entry)."""

    name: str
    description: str
    nodes: tuple[NodeSpec, ...]


def format_param_value(value: Any) -> str:
    """A parameter value as ``-p name:=VALUE`` text (YAML, as rcl parses it)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)) and not isinstance(value, bool):
        text = str(value) if not isinstance(value, str) else value
        if isinstance(value, str) and (value == "" or yaml.safe_load(value) != value):
            # strings that YAML would read as something else (numbers, bools, '') get quoted
            text = "'" + value.replace("'", "''") + "'"
        return text
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_param_value(v) for v in value) + "]"
    raise ConfigError(f"unsupported parameter value {value!r}")


def parse_override(text: str) -> tuple[str, str, Any]:
    """``node.param:=value`` -> ``(node, param, value)``; the value is read as YAML.

    Raises:
        ConfigError: not of that form.
    """
    if ":=" not in text or "." not in text.split(":=", 1)[0]:
        raise ConfigError(f"override {text!r} is not NODE.PARAM:=VALUE")
    lhs, raw = text.split(":=", 1)
    node, param = lhs.split(".", 1)
    if not node or not param:
        raise ConfigError(f"override {text!r} is not NODE.PARAM:=VALUE")
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError as err:
        raise ConfigError(f"override {text!r}: bad value ({err})") from err
    return node, param, value


def _read(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read {path}: {err}") from err
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict) or not isinstance(
        data.get("profiles"), dict
    ):
        raise ConfigError(f"{path}: needs mappings 'nodes' and 'profiles'")
    return data


def profile_names(path: str | Path) -> list[str]:
    """Names of the profiles in a nodes YAML file."""
    return list(_read(Path(path))["profiles"])


def load_profile(
    path: str | Path,
    profile: str,
    overrides: Sequence[tuple[str, str, Any]] = (),
    only: Sequence[str] | None = None,
) -> Profile:
    """Resolve one profile of a nodes YAML file.

    Args:
        path: the YAML file (``config/nodes.yaml``).
        profile: profile name.
        overrides: ``(node, param, value)`` applied last (see :func:`parse_override`).
        only: keep only these node keys (in profile order).

    Raises:
        ConfigError: unknown profile/node, missing fields, missing params file.
    """
    path = Path(path).resolve()
    data = _read(path)
    profiles = data["profiles"]
    if profile not in profiles:
        raise ConfigError(f"{path}: no profile {profile!r} (have: {', '.join(profiles)})")
    prof = profiles[profile] or {}
    keys = list(prof.get("nodes") or [])
    if only is not None:
        unknown = [k for k in only if k not in keys]
        if unknown:
            raise ConfigError(f"profile {profile!r} has no nodes {unknown}")
        keys = [k for k in keys if k in only]
    prof_params = prof.get("parameters") or {}
    prof_files = prof.get("params_files") or {}
    extra: dict[str, dict[str, Any]] = {}
    for node, param, value in overrides:
        if node not in keys:
            raise ConfigError(f"override for {node!r}, which profile {profile!r} does not start")
        extra.setdefault(node, {})[param] = value
    specs: list[NodeSpec] = []
    for key in keys:
        raw = data["nodes"].get(key)
        if not isinstance(raw, dict):
            raise ConfigError(f"{path}: profile {profile!r} names unknown node {key!r}")
        try:
            package, executable = str(raw["package"]), str(raw["executable"])
        except KeyError as err:
            raise ConfigError(f"{path}: node {key!r} lacks {err}") from None
        files = []
        for rel in [*(raw.get("params_files") or []), *(prof_files.get(key) or [])]:
            f = (path.parent / rel).resolve()
            if not f.is_file():
                raise ConfigError(f"{path}: params file {f} of node {key!r} does not exist")
            files.append(f)
        params: dict[str, Any] = {}
        params.update(raw.get("parameters") or {})
        params.update(prof_params.get(key) or {})
        params.update(extra.get(key, {}))
        specs.append(
            NodeSpec(
                key=key,
                package=package,
                executable=executable,
                name=str(raw.get("name") or ""),
                params_files=tuple(files),
                parameters=params,
                remappings={str(k): str(v) for k, v in (raw.get("remappings") or {}).items()},
            )
        )
    return Profile(profile, str(prof.get("description") or ""), tuple(specs))
