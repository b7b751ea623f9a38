"""Use a colcon install base from an already running Python (what ``bin/klsac-run`` does for
a new process).

``bin/klsac-run`` sets ``AMENT_PREFIX_PATH``, ``PYTHONPATH`` and ``LD_LIBRARY_PATH`` before
Python starts. A process that is already running (pytest, a notebook) cannot change its own
library search path, so :func:`activate` instead

* prepends every package prefix to ``AMENT_PREFIX_PATH`` (ament index lookups, ``ros2 run``
  rule) and the venv,
* puts the prefixes' ``site-packages`` on ``sys.path`` (after the current entries, so
  sources on ``sys.path`` keep precedence) and on ``PYTHONPATH`` for child processes,
* loads the interface packages' typesupport libraries (``lib/lib*__rosidl_*.so``) with
  ``RTLD_GLOBAL`` so their Python extensions resolve, and puts ``lib/`` on
  ``LD_LIBRARY_PATH`` for child processes.
"""

from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

__all__ = ["activate", "package_prefixes"]

#: Order in which the rosidl libraries of one interface package depend on each other.
_LIB_ORDER = (
    "rosidl_generator_c",
    "rosidl_typesupport_c",
    "rosidl_typesupport_cpp",
    "rosidl_typesupport_introspection_c",
    "rosidl_typesupport_introspection_cpp",
    "rosidl_typesupport_fastrtps_c",
    "rosidl_typesupport_fastrtps_cpp",
    "rosidl_generator_py",
)


def package_prefixes(install_base: str | Path) -> list[Path]:
    """Package prefixes (``<install_base>/<pkg>``) that carry an ament index entry."""
    base = Path(install_base)
    if not base.is_dir():
        return []
    return sorted(
        p for p in base.iterdir() if (p / "share" / "ament_index" / "resource_index" / "packages").is_dir()
    )


def _prepend(var: str, entries: list[str]) -> None:
    old = [e for e in os.environ.get(var, "").split(os.pathsep) if e]
    new = [e for e in entries if e not in old]
    os.environ[var] = os.pathsep.join(new + old)


def activate(install_base: str | Path, venv: str | Path | None = None) -> list[Path]:
    """Make the packages of ``install_base`` usable from this process and its children.

    Returns:
        The package prefixes found.

    Raises:
        FileNotFoundError: no package prefix under ``install_base``.
    """
    prefixes = package_prefixes(install_base)
    if not prefixes:
        raise FileNotFoundError(f"no colcon-installed packages under {install_base} (build the workspace first)")
    ament = [str(p) for p in prefixes] + ([str(venv)] if venv else [sys.prefix])
    _prepend("AMENT_PREFIX_PATH", ament)
    site = [str(sp) for p in prefixes for sp in sorted(p.glob("lib/python3*/site-packages"))]
    _prepend("PYTHONPATH", site)
    for sp in site:
        if sp not in sys.path:
            sys.path.append(sp)
    libdirs = [str(p / "lib") for p in prefixes if (p / "lib").is_dir()]
    _prepend("LD_LIBRARY_PATH", libdirs)
    for prefix in prefixes:
        libdir = prefix / "lib"
        for kind in _LIB_ORDER:
            for lib in sorted(libdir.glob(f"lib*__{kind}.so")):
                ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
    return prefixes
