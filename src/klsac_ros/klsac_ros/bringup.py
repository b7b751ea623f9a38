"""Pure-Python bring-up: start a profile's nodes as processes and supervise them.

``ros2 launch`` is not available here, so ``klsac_ros bringup`` does its job for the
profiles of klsac_ros's ``config/nodes.yaml`` (the launch files in ``launch/`` read the
same file on a real ROS install):

* every node runs as its own process, found by the ``ros2 run`` rule
  (:func:`klsac_ros.run.find_executable`) and started with the profile's
  ``--ros-args --params-file ... -p ...``;
* each child's output is relayed line by line with a ``[key]`` prefix;
* Ctrl-C / SIGTERM, or any child exiting, shuts every child down: SIGINT (rclpy's clean
  shutdown), then SIGTERM after ``grace`` seconds, then SIGKILL. Each child runs in its own
  process group, so a terminal's Ctrl-C reaches only the supervisor, which then stops the
  children in order.

Usage::

    bin/klsac-run klsac_ros bringup --profile sim
    bin/klsac-run klsac_ros bringup --profile sim_ground_truth -o policy_node.dry_run:=true
    bin/klsac-run klsac_ros bringup --profile real -o policy_node.checkpoint:=DIR \
        -o policy_node.managed:=true    # = real.launch.py managed:=true (lifecycle node)
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from klsac_ros.nodes_config import ConfigError, NodeSpec, Profile, load_profile, parse_override
from klsac_ros.run import ExecutableNotFoundError, command_for

__all__ = ["CHECKOUT_CONFIG", "ManagedProcess", "Supervisor", "default_config_path", "main", "repo_root"]

#: The node graph in a repository checkout (installed as ``share/klsac_ros/config/nodes.yaml``).
CHECKOUT_CONFIG = Path("src") / "klsac_ros" / "config" / "nodes.yaml"


def default_config_path() -> Path:
    """klsac_ros's ``config/nodes.yaml``: the repository's (``KLSAC_REPO_ROOT``) or the installed one."""
    root = os.environ.get("KLSAC_REPO_ROOT")
    if root and (Path(root) / CHECKOUT_CONFIG).is_file():
        return Path(root) / CHECKOUT_CONFIG
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("klsac_ros")) / "config" / "nodes.yaml"
    except Exception:  # noqa: BLE001 - fall back to the working directory
        return CHECKOUT_CONFIG


def repo_root(config: Path | None = None) -> Path:
    """The folder above ``models/``, ``runs/`` and the learning ``config/`` for a nodes YAML.

    The checkout's root for a checkout's ``src/klsac_ros/config/nodes.yaml``, else the
    folder above the file's own folder. ``config`` defaults to :func:`default_config_path`.
    """
    path = (config or default_config_path()).resolve()
    depth = len(CHECKOUT_CONFIG.parts)
    if path.parts[-depth:] == CHECKOUT_CONFIG.parts:
        return path.parents[depth - 1]
    return path.parent.parent


@dataclass
class ManagedProcess:
    """One supervised child."""

    spec: NodeSpec
    argv: list[str]
    popen: subprocess.Popen[bytes]
    relay: threading.Thread | None = None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()


class Supervisor:
    """Start nodes, watch them, stop them all together.

    Args:
        profile: resolved profile (:func:`klsac_ros.nodes_config.load_profile`).
        grace: seconds between SIGINT and SIGTERM (and between SIGTERM and SIGKILL).
        output: stream the children's prefixed lines go to (None: inherit, no prefix).
        log_dir: if set, each child's output also goes to ``<log_dir>/<key>.log``.
        env: environment of the children (default: this process's).
    """

    def __init__(
        self,
        profile: Profile,
        grace: float = 5.0,
        output: IO[str] | None = sys.stdout,
        log_dir: str | Path | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.profile = profile
        self.grace = grace
        self.output = output
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = dict(os.environ if env is None else env)
        self.processes: list[ManagedProcess] = []
        self._out_lock = threading.Lock()
        self._stopping = False

    # -- start ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start every node of the profile, in order.

        Raises:
            ExecutableNotFoundError: a node's executable is not installed (nothing keeps
                running: the nodes started so far are stopped first).
        """
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            for spec in self.profile.nodes:
                self._start_one(spec)
        except Exception:
            self.shutdown()
            raise

    def _start_one(self, spec: NodeSpec) -> ManagedProcess:
        argv = command_for(spec.package, spec.executable, spec.ros_args())
        pipe = self.output is not None or self.log_dir is not None
        popen = subprocess.Popen(
            argv,
            env=self.env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if pipe else None,
            stderr=subprocess.STDOUT if pipe else None,
            start_new_session=True,
        )
        proc = ManagedProcess(spec, argv, popen)
        if pipe and popen.stdout is not None:
            proc.relay = threading.Thread(target=self._relay, args=(proc,), daemon=True)
            proc.relay.start()
        self.processes.append(proc)
        self._say(f"started {spec.key} (pid {popen.pid}): {' '.join(argv)}")
        return proc

    def _relay(self, proc: ManagedProcess) -> None:
        assert proc.popen.stdout is not None
        log = open(self.log_dir / f"{proc.spec.key}.log", "a") if self.log_dir else None  # noqa: SIM115
        try:
            for raw in iter(proc.popen.stdout.readline, b""):
                line = raw.decode(errors="replace").rstrip("\n")
                if log is not None:
                    log.write(line + "\n")
                    log.flush()
                if self.output is not None:
                    with self._out_lock:
                        self.output.write(f"[{proc.spec.key}] {line}\n")
                        self.output.flush()
        finally:
            if log is not None:
                log.close()

    def _say(self, text: str) -> None:
        if self.output is not None:
            with self._out_lock:
                self.output.write(f"[bringup] {text}\n")
                self.output.flush()

    # -- supervise -----------------------------------------------------------------------
    def exited(self) -> list[ManagedProcess]:
        """Children that have exited."""
        return [p for p in self.processes if p.returncode is not None]

    def wait(self, stop: Callable[[], bool] = lambda: False, poll: float = 0.1) -> ManagedProcess | None:
        """Block until a child exits (returned) or ``stop()`` turns true (None)."""
        while not stop():
            dead = self.exited()
            if dead:
                return dead[0]
            time.sleep(poll)
        return None

    # -- stop ----------------------------------------------------------------------------
    def _signal(self, proc: ManagedProcess, sig: int) -> None:
        if proc.returncode is not None:
            return
        try:
            os.killpg(proc.popen.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def shutdown(self) -> dict[str, int]:
        """Stop every child (reverse start order): SIGINT, then SIGTERM, then SIGKILL.

        Returns:
            Exit code of each child by key (negative: killed by that signal).
        """
        if self._stopping:
            return {p.spec.key: p.popen.wait() for p in self.processes}
        self._stopping = True
        alive = [p for p in reversed(self.processes) if p.returncode is None]
        for sig, wait_s in ((signal.SIGINT, self.grace), (signal.SIGTERM, self.grace), (signal.SIGKILL, 5.0)):
            if not alive:
                break
            if sig != signal.SIGINT:
                self._say(f"{', '.join(p.spec.key for p in alive)} still running: {signal.Signals(sig).name}")
            for proc in alive:
                self._signal(proc, sig)
            deadline = time.monotonic() + wait_s
            while alive and time.monotonic() < deadline:
                alive = [p for p in alive if p.returncode is None]
                time.sleep(0.05)
        for proc in self.processes:
            # Reap the whole group: a node may have left children of its own.
            if proc.returncode is None:
                self._signal(proc, signal.SIGKILL)
            proc.popen.wait()
            if proc.relay is not None:
                proc.relay.join(timeout=2.0)
        codes = {p.spec.key: int(p.popen.returncode) for p in self.processes}
        self._say("all nodes stopped: " + ", ".join(f"{k}={c}" for k, c in codes.items()))
        return codes

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="klsac_ros bringup",
        description="Start the nodes of a nodes.yaml profile as supervised processes.",
    )
    parser.add_argument("--config", type=Path, default=None,
                        help="nodes YAML (default: klsac_ros's config/nodes.yaml, the repository's or the installed one)")
    parser.add_argument("--profile", default="sim", help="profile to start (default: sim)")
    parser.add_argument(
        "-o",
        "--override",
        action="append",
        default=[],
        metavar="NODE.PARAM:=VALUE",
        help="parameter override (repeatable)",
    )
    parser.add_argument("--only", nargs="+", default=None, metavar="NODE", help="start only these nodes")
    parser.add_argument("--grace", type=float, default=5.0, help="seconds between SIGINT and SIGTERM")
    parser.add_argument("--log-dir", type=Path, default=None, help="also write <node>.log files here")
    parser.add_argument("--list", action="store_true", help="print the resolved commands and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``klsac_ros bringup``: exit 0 after Ctrl-C, 1 if a node died."""
    args = build_parser().parse_args(argv)
    config = args.config or default_config_path()
    try:
        profile = load_profile(config, args.profile, [parse_override(o) for o in args.override], args.only)
    except ConfigError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    if args.list:
        for spec in profile.nodes:
            try:
                print(" ".join(command_for(spec.package, spec.executable, spec.ros_args())))
            except ExecutableNotFoundError as err:
                print(f"# {spec.key}: {err}")
        return 0
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sup = Supervisor(profile, grace=args.grace, log_dir=args.log_dir)
    try:
        sup.start()
    except ExecutableNotFoundError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    dead = sup.wait(stop.is_set)
    if dead is not None:
        sup._say(f"{dead.spec.key} exited with code {dead.returncode}: shutting everything down")
    else:
        sup._say("shutdown requested")
    sup.shutdown()
    return 1 if dead is not None else 0


if __name__ == "__main__":
    sys.exit(main())
