"""The console entry of a node: one home for ``rclpy.init`` -> construct -> spin -> clean up.

A node that cannot start (a bad parameter: out of its range, of the wrong type or not one of
its choices; a bad checkpoint: the errors listed by the caller) prints one line ``NAME: cannot start: ...`` and exits 2, with no traceback. An
error once the node runs is a bug and keeps its traceback. Ctrl-C and an external shutdown
end the spin quietly; the node is destroyed and rclpy shut down in every case.

A node with work to finish at shutdown (trainer_node: stop its training thread, write the
final checkpoint) passes ``on_shutdown``. Then SIGINT and SIGTERM do not shut the ROS context
down (rclpy's own handlers would, before the node could log or publish again): they stop the
spin, the hook runs once with the context still valid, and only then is the node destroyed.
A second SIGINT while the hook runs is ignored; SIGTERM still interrupts it (the escalation
step of a supervisor), and SIGKILL skips everything.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["run_node"]


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def run_node(name: str, make: Callable[[], Any], args: list[str] | None = None,
             start_errors: tuple[type[BaseException], ...] = (ValueError,),
             before_spin: Callable[[], None] | None = None,
             on_shutdown: Callable[[Any], None] | None = None) -> None:
    """Run the node built by ``make`` until shutdown (see the module docstring).

    Args:
        name: the node's name in the one-line start error.
        make: builds the node (after ``rclpy.init``).
        args: ROS command-line arguments (``rclpy.init(args=...)``).
        start_errors: exceptions of ``make`` (and ``before_spin``) reported as "cannot start".
        before_spin: run once the node exists, before spinning (e.g. ``gc.freeze``).
        on_shutdown: called once with the node when the spin ends (SIGINT, SIGTERM, an
            external shutdown or an error), before the node is destroyed, with the ROS
            context still valid; not called if the node was never built.
    """
    import rclpy
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # a parameter outside its declared range or of the wrong type is bad input, as a bad choice is
    start_errors = (*start_errors, InvalidParameterValueException, InvalidParameterTypeException)
    previous: dict[int, Any] = {}
    if on_shutdown is None:
        rclpy.init(args=args)
    else:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        previous = {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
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
        try:
            if node is not None and on_shutdown is not None:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                on_shutdown(node)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    if code:
        sys.exit(code)
