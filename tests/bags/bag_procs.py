"""Child processes of the bag tests that are always killed (imported by conftest and tests;
kept out of conftest.py so that test modules never import a conftest by name)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


class Child:
    """A child process whose output lines are collected by a thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def send_signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def wait_for_line(self, text: str, timeout: float) -> None:
        """Block until an output line contains ``text``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(self.lines)):
                return
            if self.proc.poll() is not None:
                self._thread.join(timeout=2)
                if any(text in line for line in self.lines):
                    return
                break
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not seen within {timeout} s; output:\n" + self.output)

    def finish(self, timeout: float) -> str:
        """Wait for the exit; returns all output."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired as err:
            raise AssertionError(f"child did not exit in {timeout} s; output:\n{self.output}") from err
        self._thread.join(timeout=5)
        return self.output

    @property
    def output(self) -> str:
        return "\n".join(self.lines)


class Children:
    """Starts child processes and guarantees they are gone at teardown."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.procs: list[Child] = []

    def start(self, *args: str | os.PathLike[str], cwd: Path = REPO) -> Child:
        proc = subprocess.Popen(
            [PYTHON, *map(str, args)],
            env=self.env,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        child = Child(proc)
        self.procs.append(child)
        return child

    def bag(self, *args: str | os.PathLike[str]) -> Child:
        """``python -m klsac_ros.bag ARGS`` as a child."""
        return self.start("-m", "klsac_ros.bag", *args)

    def kill_all(self) -> None:
        for child in self.procs:
            child.send_signal(signal.SIGTERM)
        for child in self.procs:
            try:
                child.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait(timeout=5)
