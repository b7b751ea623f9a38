"""Helpers shared by the ROS node tests (spinning, logs, test checkpoints)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def spin_until(node: Any, cond: Callable[[], bool], timeout: float) -> bool:
    """Spin ``node`` until ``cond()`` holds or ``timeout`` seconds pass; returns ``cond()``."""
    import rclpy

    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return cond()
        rclpy.spin_once(node, timeout_sec=0.02)
    return True


def spin_for(node: Any, seconds: float) -> None:
    """Spin ``node`` for ``seconds``."""
    import rclpy

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)


def logs_of(sup: Any) -> str:
    """All node logs of a supervisor (for assertion messages)."""
    out = []
    if sup.log_dir is not None:
        for f in sorted(Path(sup.log_dir).glob("*.log")):
            out.append(f"--- {f.name}\n" + "\n".join(f.read_text().splitlines()[-30:]))
    return "\n".join(out)


def write_random_checkpoint(path: Path, obstacles: bool = False, seed: int = 0, last_action: bool = False,
                            provenance: dict | None = None) -> Path:
    """A klsac_core policy checkpoint with an untrained actor (for node plumbing tests);
    ``last_action``: for states with the previous increment (``EnvConfig.observe_last_action``);
    ``provenance``: an exported model's ``provenance.json`` (e.g. its ``env_config``)."""
    import torch

    from klsac_core.actor import SquashedGaussianActor
    from klsac_core.checkpoint import write_checkpoint
    from klsac_core.policy import POLICY_FILE, ActorPolicy
    from ur5_sim_bridge.envs import EnvConfig, observation_bounds

    lo, hi = observation_bounds(EnvConfig(observe_last_action=last_action), obstacles)
    actor = SquashedGaussianActor(len(lo), 6, (32, 32), -5.0, 2.0, generator=torch.Generator().manual_seed(seed))
    files = {POLICY_FILE: ActorPolicy(actor, lo, hi).state_bytes()}
    if provenance is not None:
        import json

        from klsac_core.policy import PROVENANCE_FILE

        files[PROVENANCE_FILE] = json.dumps(provenance).encode("utf-8")
    write_checkpoint(path, files)
    return path

