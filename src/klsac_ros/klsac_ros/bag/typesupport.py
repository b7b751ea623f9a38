"""Message types by name: Python classes for rclpy, definitions and hashes for the bag.

rosbag2 embeds each topic's message definition (``ros2msg`` text with its dependencies)
and its RIHS01 type hash. Definitions come from the rosbags typestore for the standard
Jazzy types; other types (e.g. a custom ``klsac_interfaces`` package) are read from the
``share/<pkg>/msg/<Name>.msg`` files that every ROS 2 interface package installs, and
registered in the typestore so that rosbags can also decode them.

``rosidl_runtime_py`` (``get_message``) is not installable here, so Python classes are
looked up with :func:`importlib.import_module` (``<pkg>.msg``), as it does.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Nodetype, Typestore

from .errors import UnknownMessageTypeError

__all__ = [
    "normalize_type",
    "message_class",
    "find_interface_file",
    "TypeRegistry",
]


def normalize_type(msgtype: str) -> str:
    """Return the ``pkg/msg/Name`` form of ``pkg/Name`` or ``pkg/msg/Name``.

    Raises:
        UnknownMessageTypeError: the name has neither form.
    """
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != "msg":
        raise UnknownMessageTypeError(f"{msgtype!r} is not a message type name (pkg/msg/Name)")
    return "/".join(parts)


def message_class(msgtype: str) -> Any:
    """Import the rclpy message class of ``pkg/msg/Name``.

    Raises:
        UnknownMessageTypeError: the package or the message is not importable here.
    """
    pkg, _, name = normalize_type(msgtype).split("/")
    try:
        module = importlib.import_module(f"{pkg}.msg")
    except ImportError as err:
        raise UnknownMessageTypeError(
            f"message package {pkg!r} of {msgtype} is not importable here ({err}); "
            "source its workspace (install/setup.bash) first"
        ) from err
    try:
        return getattr(module, name)
    except AttributeError as err:
        raise UnknownMessageTypeError(f"{pkg}.msg has no message {name!r}") from err


def _share_roots(pkg: str) -> list[Path]:
    """Folders that may hold ``<pkg>/msg/*.msg``: ament prefixes, this prefix, the module's."""
    roots: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            roots.append(Path(prefix) / "share")
    roots.append(Path(sys.prefix) / "share")
    try:
        module = importlib.import_module(pkg)
    except ImportError:
        module = None
    if module is not None and getattr(module, "__file__", None):
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>/share
        here = Path(str(module.__file__)).resolve()
        roots.extend(parent / "share" for parent in here.parents[1:6])
    return roots


def find_interface_file(msgtype: str, extra_roots: Sequence[Path] = ()) -> Path | None:
    """The installed ``.msg`` file of ``pkg/msg/Name`` (also under ``extra_roots``), or ``None``.

    ``extra_roots`` are folders holding ``<pkg>/msg/<Name>.msg``, e.g. a source tree's ``src``.
    """
    pkg, _, name = normalize_type(msgtype).split("/")
    for root in [*map(Path, extra_roots), *_share_roots(pkg)]:
        candidate = root / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


def _nested_names(fields: list[Any]) -> list[str]:
    """Type names of the message-typed fields of a rosbags field list."""
    names: list[str] = []
    for _fname, (node, detail) in fields:
        if node == Nodetype.NAME:
            names.append(detail)
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (subnode, subdetail), _count = detail
            if subnode == Nodetype.NAME:
                names.append(subdetail)
    return names


class TypeRegistry:
    """A rosbags typestore that learns custom types from installed ``.msg`` files.

    Args:
        typestore: start from this store (default: a fresh ROS 2 Jazzy store).
        extra_roots: more folders holding ``<pkg>/msg/<Name>.msg`` (searched first).
    """

    def __init__(self, typestore: Typestore | None = None, extra_roots: Sequence[Path] = ()) -> None:
        self.typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self.extra_roots = [Path(p) for p in extra_roots]

    def knows(self, msgtype: str) -> bool:
        """Whether the store can describe ``msgtype`` (after trying to learn it)."""
        try:
            self.ensure(msgtype)
        except UnknownMessageTypeError:
            return False
        return True

    def ensure(self, msgtype: str) -> None:
        """Register ``msgtype`` and every type it uses, from installed ``.msg`` files.

        Raises:
            UnknownMessageTypeError: some needed ``.msg`` file is not installed here.
        """
        pending = [normalize_type(msgtype)]
        seen: set[str] = set()
        while pending:
            name = pending.pop()
            if name in seen:
                continue
            seen.add(name)
            if name not in self.typestore.fielddefs:
                path = find_interface_file(name, self.extra_roots)
                if path is None:
                    raise UnknownMessageTypeError(
                        f"no definition of {name} here (not a standard Jazzy type and no "
                        f"share/{name.split('/')[0]}/msg/{name.split('/')[2]}.msg found)"
                    )
                self.typestore.register(get_types_from_msg(path.read_text(), name))
            _consts, fields = self.typestore.fielddefs[name]
            pending.extend(_nested_names(fields))

    def register_definition(self, msgtype: str, msgdef: str) -> None:
        """Register a type from a bag's embedded ``ros2msg`` definition (with dependencies)."""
        from rosbags.typesys.msg import get_types_from_msg as parse

        self.typestore.register(parse(msgdef, normalize_type(msgtype)))

    def definition(self, msgtype: str) -> tuple[str, str]:
        """``(ros2msg definition text with dependencies, RIHS01 hash)`` of ``msgtype``.

        Raises:
            UnknownMessageTypeError: the type cannot be described here.
        """
        name = normalize_type(msgtype)
        self.ensure(name)
        msgdef, _md5 = self.typestore.generate_msgdef(name, ros_version=2)
        return msgdef, self.typestore.hash_rihs01(name)
