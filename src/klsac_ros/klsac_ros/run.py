"""``ros2 run`` without ros2cli: find an installed executable through the ament index.

The rule is exactly the one of ``ros2 run PKG EXE``: the package's install prefix comes
from the ament resource index on ``AMENT_PREFIX_PATH``
(:func:`ament_index_python.packages.get_package_prefix`), and the executable is the file
named ``EXE`` in ``<prefix>/lib/<PKG>/``. Everything after ``EXE`` (including
``--ros-args ...``) is passed on unchanged.

Usage (through ``bin/klsac-run``, which sets up the environment first)::

    bin/klsac-run ur5_sim_bridge sim_node --ros-args -p lockstep:=true
    bin/klsac-run --prefix 'time' klsac_ros policy_node --ros-args --params-file f.yaml
    bin/klsac-run --list klsac_ros
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

__all__ = ["ExecutableNotFoundError", "command_for", "find_executable", "list_executables", "main"]

USAGE = """usage: klsac-run [--prefix PREFIX] PACKAGE EXECUTABLE [ARGS ...] [--ros-args ...]
       klsac-run --list PACKAGE
       klsac-run -m MODULE [ARGS ...]      (run a Python module in this environment)
       klsac-run --exec COMMAND [ARGS ...] (run any command in this environment)

Runs <prefix>/lib/PACKAGE/EXECUTABLE where <prefix> is PACKAGE's install prefix in the
ament index (AMENT_PREFIX_PATH): the rule of `ros2 run`."""


class ExecutableNotFoundError(LookupError):
    """The package is not in the ament index, or has no such executable."""


def list_executables(package: str) -> list[str]:
    """Executables installed in ``<prefix>/lib/<package>/`` (sorted).

    Raises:
        ExecutableNotFoundError: the package is not in the ament index.
    """
    try:
        prefix = Path(get_package_prefix(package))
    except (PackageNotFoundError, ValueError) as err:
        raise ExecutableNotFoundError(f"package {package!r} not found in the ament index ({err})") from err
    libdir = prefix / "lib" / package
    if not libdir.is_dir():
        return []
    return sorted(p.name for p in libdir.iterdir() if p.is_file() and os.access(p, os.X_OK))


def find_executable(package: str, executable: str) -> Path:
    """Path of ``executable`` of ``package`` by the ``ros2 run`` rule.

    Raises:
        ExecutableNotFoundError: unknown package, or no executable file of that name.
    """
    try:
        prefix = Path(get_package_prefix(package))
    except (PackageNotFoundError, ValueError) as err:
        raise ExecutableNotFoundError(f"package {package!r} not found in the ament index ({err})") from err
    path = prefix / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        available = list_executables(package)
        raise ExecutableNotFoundError(
            f"no executable {executable!r} in {path.parent} (available: {', '.join(available) or 'none'})"
        )
    return path


def command_for(package: str, executable: str, args: Sequence[str] = (), prefix: str = "") -> list[str]:
    """argv that runs ``executable`` of ``package`` with ``args`` (``prefix`` split like a shell)."""
    return [*shlex.split(prefix), str(find_executable(package, executable)), *args]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m klsac_ros.run`` (used by ``bin/klsac-run``): execs the node."""
    args = list(sys.argv[1:] if argv is None else argv)
    prefix = ""
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if args else 2
    if args[0] == "--list":
        if len(args) != 2:
            print(USAGE, file=sys.stderr)
            return 2
        try:
            print("\n".join(list_executables(args[1])))
        except ExecutableNotFoundError as err:
            print(f"klsac-run: {err}", file=sys.stderr)
            return 1
        return 0
    if args[0] == "--prefix" or args[0].startswith("--prefix="):
        if "=" in args[0]:
            prefix = args.pop(0).split("=", 1)[1]
        else:
            if len(args) < 2:
                print(USAGE, file=sys.stderr)
                return 2
            args.pop(0)
            prefix = args.pop(0)
    if len(args) < 2:
        print(USAGE, file=sys.stderr)
        return 2
    package, executable, rest = args[0], args[1], args[2:]
    try:
        cmd = command_for(package, executable, rest, prefix)
    except ExecutableNotFoundError as err:
        print(f"klsac-run: {err}", file=sys.stderr)
        return 1
    sys.stdout.flush()
    os.execvp(cmd[0], cmd)
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
