"""The node graph of a bring-up, read from ``nodes.yaml`` (pure, no ROS).

The file is klsac_ros's (``src/klsac_ros/config/nodes.yaml``, installed as
``share/klsac_ros/config/nodes.yaml``).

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
        params_files: [package://klsac_ros/config/policy_node.yaml]   # see below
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

A params file is ``package://PKG/PATH`` (``PATH`` inside the package's share folder, the
ROS resource-URI form; see :func:`package_share`) or a path relative to the YAML file's
folder. Each node's parameter file lives in the package that owns the node, and that
package installs it.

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
    "package_share",
    "parse_override",
    "profile_names",
    "resolve_params_file",
]

#: Prefix of a params file named by its package (``package://PKG/PATH``).
PACKAGE_URI = "package://"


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


def _package_root(path: Path) -> Path | None:
    """The nearest folder at or above ``path`` holding a ``package.xml``."""
    for folder in (path, *path.parents):
        if (folder / "package.xml").is_file():
            return folder
    return None


def package_share(package: str, near: str | Path | None = None) -> Path:
    """The folder of ``package`` that ``share/<package>`` is on an installed system.

    In the tree ``near`` lies in first: next to the package holding ``near`` (``src/<package>``
    in the repository checkout, ``share/<package>`` of a merged install), so the repository's
    files refer to the repository's files. Otherwise the ament index's share directory
    (``ament_index_python.get_package_share_directory``, what ``FindPackageShare`` gives).

    Raises:
        ConfigError: neither knows ``package``.
    """
    if near is not None:
        home = _package_root(Path(near).resolve())
        if home is not None and (home.parent / package / "package.xml").is_file():
            return home.parent / package
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, OSError, ValueError) as err:  # not found: a KeyError; no index: OSError
        raise ConfigError(f"package {package!r} is neither next to {near} nor in the ament index ({err})") from None


def resolve_params_file(ref: str | Path, base: str | Path) -> Path:
    """A ``params_files`` entry of the nodes YAML ``base`` as an absolute path.

    ``package://PKG/PATH`` is ``PATH`` in :func:`package_share` of ``PKG`` (looked up from
    ``base``); any other entry is relative to ``base``'s folder. The file need not exist.

    Raises:
        ConfigError: a malformed ``package://`` entry or an unknown package.
    """
    base = Path(base).resolve()
    text = str(ref)
    if not text.startswith(PACKAGE_URI):
        return (base.parent / text).resolve()
    package, _, rel = text[len(PACKAGE_URI):].partition("/")
    if not package or not rel:
        raise ConfigError(f"{base}: params file {text!r} is not {PACKAGE_URI}PACKAGE/PATH")
    return (package_share(package, base) / rel).resolve()


def profile_names(path: str | Path) -> list[str]:
    """Names of the profiles in a nodes YAML file."""
    return list(_read(Path(path))["profiles"])


def profile_nodes(path: str | Path, profile: str) -> list[str]:
    """The node keys ``profile`` of the nodes YAML ``path`` starts, in order, without
    resolving their parameters (what :func:`load_profile` starts).

    Raises:
        ConfigError: unknown profile, unreadable file.
    """
    path = Path(path).resolve()
    profiles = _read(path)["profiles"]
    if profile not in profiles:
        raise ConfigError(f"{path}: no profile {profile!r} (have: {', '.join(profiles)})")
    return list((profiles[profile] or {}).get("nodes") or [])


def load_profile(
    path: str | Path,
    profile: str,
    overrides: Sequence[tuple[str, str, Any]] = (),
    only: Sequence[str] | None = None,
) -> Profile:
    """Resolve one profile of a nodes YAML file.

    Args:
        path: the YAML file (klsac_ros's ``config/nodes.yaml``).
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
            f = resolve_params_file(rel, path)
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
