"""Fixtures of the training-over-topics tests.

* ``workspace`` / ``domain_id`` come from ``tests/ros/conftest.py`` (rebuild of stale
  packages, activation in this process, a random ``ROS_DOMAIN_ID`` per module with
  localhost-only discovery);
* ``procs`` starts child processes (installed nodes by the ``ros2 run`` rule through
  ``bin/klsac-run``, or the helper scripts of this folder) in their own process groups
  and kills every one of them, children included, when the test ends.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
KLSAC_RUN = ROOT / "bin" / "klsac-run"

_spec = importlib.util.spec_from_file_location("_klsac_ros_tests_conftest", ROOT / "tests" / "ros" / "conftest.py")
assert _spec is not None and _spec.loader is not None
_ros_conftest = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ros_conftest)
workspace = _ros_conftest.workspace
domain_id = _ros_conftest.domain_id


class Proc:
    """A child process; its output goes to a log file (read with :attr:`output`)."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], log: Path) -> None:
        self.name = name
        self.argv = argv
        self.log = log
        self._fh = open(log, "w")  # noqa: SIM115 - closed in stop()
        self.popen = subprocess.Popen(
            argv, env=env, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=self._fh, stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def output(self) -> str:
        if not self._fh.closed:  # still running (stop() closes it)
            self._fh.flush()
        try:
            return self.log.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait_for(self, text: str, timeout: float) -> None:
        """Block until ``text`` appears in the output (fails if the process exits first)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output:
                return
            if not self.alive():
                break
            time.sleep(0.1)
        if text in self.output:
            return
        raise AssertionError(f"{self.name}: {text!r} not seen in {timeout} s (alive={self.alive()}):\n{self.tail()}")

    def wait(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired as err:
            raise AssertionError(f"{self.name} did not exit within {timeout} s:\n{self.tail()}") from err

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def kill9(self) -> None:
        """SIGKILL the process (and its group): no handler, no final checkpoint."""
        self.signal_group(signal.SIGKILL)
        self.popen.wait(timeout=10)

    def stop(self, grace: float = 8.0) -> None:
        """SIGINT, then SIGTERM, then SIGKILL (whole process group)."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
            if not self.alive():
                break
            self.signal_group(sig)
            try:
                self.popen.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self.signal_group(signal.SIGKILL)  # stray grandchildren
        self._fh.close()

    def tail(self, n: int = 40) -> str:
        return "\n".join(self.output.splitlines()[-n:])


class Procs:
    """Starts children; :meth:`stop_all` (run at teardown) ends them all."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.started: list[Proc] = []
        self._lock = threading.Lock()

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        env["PYTHONUNBUFFERED"] = "1"
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        return env

    def node(self, name: str, package: str, executable: str, *ros_args: str) -> Proc:
        """``bin/klsac-run PACKAGE EXECUTABLE --ros-args ...`` (the ``ros2 run`` rule)."""
        argv = [str(KLSAC_RUN), package, executable, "--ros-args", *ros_args]
        return self._start(name, argv)

    def script(self, name: str, module: str, *args: str) -> Proc:
        """``bin/klsac-run -m MODULE ARGS`` (a helper of this folder, same environment as nodes)."""
        return self._start(name, [str(KLSAC_RUN), "-m", module, *args])

    def _start(self, name: str, argv: list[str]) -> Proc:
        with self._lock:
            log = self.tmp / f"{name}-{len(self.started)}.log"
            proc = Proc(name, argv, self._env(), log)
            self.started.append(proc)
            return proc

    def stop_all(self) -> None:
        for proc in reversed(self.started):
            proc.stop()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name} ({p.log})\n{p.tail(25)}" for p in self.started)


@pytest.fixture(scope="session", autouse=True)
def _single_threaded_numerics() -> None:
    """One BLAS / torch thread in the test process too (the nodes' default)."""
    from klsac_ros.training.threads import limit_threads

    limit_threads(1, 1)


@pytest.fixture
def procs(domain_id: int, tmp_path: Path) -> Iterator[Procs]:
    """Child processes on the module's ROS domain, all stopped at teardown."""
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()


def read_json(path: Path, timeout: float = 0.0) -> Any:
    """JSON file contents (waits up to ``timeout`` for it to appear)."""
    deadline = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    return json.loads(path.read_text())


def trainer_args(checkpoint_dir: Path | None, overrides: dict[str, Any], workers: tuple[str, ...] = ("w0",),
                 config_file: Path | None = None) -> list[str]:
    """``--ros-args`` tail for trainer_node."""
    args = ["-p", f"config_file:={config_file or ROOT / 'config' / 'trainer.yaml'}",
            "-p", f"overrides:='{json.dumps(overrides)}'",
            "-p", f"workers:=[{', '.join(workers)}]"]
    if checkpoint_dir is not None:
        args += ["-p", f"checkpoint_dir:={checkpoint_dir}"]
    return args


def python() -> str:
    return sys.executable


WaitFn = Callable[[Callable[[], bool], float], bool]


def wait_until(cond: Callable[[], bool], timeout: float, period: float = 0.1) -> bool:
    """Poll ``cond`` until it holds or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(period)
    return cond()


#: Wide Cartesian workspace: the safety clamp must never alter an action, so that the
#: command equals ``env.step(action)`` of the in-process run.
WIDE = ["-p", "workspace_min:=[-5.0, -5.0, -5.0]", "-p", "workspace_max:=[5.0, 5.0, 5.0]"]


def sim_worker(procs: Procs, w: str, episodes: int, seed: int, actor_seed: int, lockstep: bool = False,
               sim_extra: tuple[str, ...] = ()) -> object:
    """Start one worker of the full graph in namespace ``/w``: sim_node (lock-step stepping,
    no camera; ``sim_extra``: more of its ``--ros-args``) and policy_node in training mode;
    returns the policy node's process."""
    from klsac_ros.training.graph import worker_ros_args

    ns = worker_ros_args(w)
    procs.node(f"sim_{w}", "ur5_sim_bridge", "sim_node", "--params-file", str(ROOT / "src" / "ur5_sim_bridge" / "config" / "sim_node.yaml"),
               "-p", "publish_camera:=false", "-p", "lockstep:=true", "-p", f"seed:={seed}", *sim_extra, *ns)
    return procs.node(
        f"policy_{w}", "klsac_ros", "policy_node", "--params-file", str(ROOT / "src" / "klsac_ros" / "config" / "policy_node.yaml"),
        "-p", "training:=true", "-p", "mode:=lockstep", "-p", "object_source:=ground_truth", "-p", "use_status:=true",
        "-p", "use_sim_time:=true", "-p", "input_timeout:=5.0", "-p", f"episodes:={episodes}",
        "-p", f"episode_seed:={seed}", "-p", f"seed:={actor_seed}", "-p", f"training_lockstep:={str(lockstep).lower()}",
        *WIDE, *ns)


def worker_done(policy: object) -> int:
    """Transitions the policy node reports when its training episodes are done."""
    m = re.search(r"training episodes done: (\d+), (\d+) transitions", policy.output)  # type: ignore[attr-defined]
    assert m is not None
    return int(m.group(2))


def run_lockstep_graph(procs: Procs, tmp_path: Path, overrides: dict[str, Any], episodes: int, seed: int,
                       actor_seed: int, timeout: float, trainer_extra: tuple[str, ...] = (),
                       late_program: bool = False) -> tuple[Path, int, Proc]:
    """trainer_node (lock-step) + one full sim worker for ``episodes``; returns the checkpoint
    folder, the transitions the worker sent and the (stopped) trainer process.
    ``trainer_extra``: more ``-p name:=value`` arguments of trainer_node. ``late_program``:
    the robot program starts stopped and runs only once the simulator has re-sent the first
    training state 3 times, each copy a decision the policy node refuses
    (``rt_program_resume``): refused decisions must leave the run as it was."""
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, overrides), *trainer_extra)
    trainer.wait_for("lockstep schedule", 90)
    sim_extra = ("-p", "program_running:=false") if late_program else ()
    policy = sim_worker(procs, "w0", episodes, seed, actor_seed, lockstep=True, sim_extra=sim_extra)
    if late_program:
        resume = procs.script("resume", "rt_program_resume", "--ns", "/w0", "--resends", "3")
        assert resume.wait(timeout) == 0, resume.tail() + "\n" + policy.tail()  # type: ignore[attr-defined]
    policy.wait_for("training episodes done", timeout)  # type: ignore[attr-defined]
    sent = worker_done(policy)
    assert wait_until(lambda: "transitions" in trainer.output, 5)
    trainer.stop()
    return ckpt, sent, trainer
