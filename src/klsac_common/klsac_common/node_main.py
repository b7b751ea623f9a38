"""The console entry of a node: one home for ``rclpy.init`` -> construct -> spin -> clean up.

A node that cannot start (a bad parameter: out of its range, of the wrong type or not one of
its choices; a bad checkpoint: the errors listed by the caller) prints one line ``NAME: cannot start: ...`` and exits 2, with no traceback. An
error once the node runs is a bug and keeps its traceback. Ctrl-C and an external shutdown
end the spin quietly; the node is destroyed and rclpy shut down in every case.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["run_node"]


def run_node(name: str, make: Callable[[], Any], args: list[str] | None = None,
             start_errors: tuple[type[BaseException], ...] = (ValueError,),
             before_spin: Callable[[], None] | None = None) -> None:
    """Run the node built by ``make`` until shutdown (see the module docstring).

    Args:
        name: the node's name in the one-line start error.
        make: builds the node (after ``rclpy.init``).
        args: ROS command-line arguments (``rclpy.init(args=...)``).
        start_errors: exceptions of ``make`` (and ``before_spin``) reported as "cannot start".
        before_spin: run once the node exists, before spinning (e.g. ``gc.freeze``).
    """
    import rclpy
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException

    # a parameter outside its declared range or of the wrong type is bad input, as a bad choice is
    start_errors = (*start_errors, InvalidParameterValueException, InvalidParameterTypeException)
    rclpy.init(args=args)
    node: Any = None
    code = 0
    try:
        try:
            node = make()
            if before_spin is not None:
                before_spin()
        except start_errors as err:
            print(f"{name}: cannot start: {err}", file=sys.stderr, flush=True)
            code = 2
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)
