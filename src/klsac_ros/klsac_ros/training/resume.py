"""Periodic atomic checkpoints of a training run over topics, and resuming from them.

Layout of ``checkpoint_dir``::

    LATEST                     one line: the name of the newest complete generation
    gen-000042/agent/          KLSAC.save(): dictionary, critics, actor, optimisers,
                               generators, counters and the replay buffer
    gen-000042/trainer/        klsac_core.checkpoint: trainer.json (run id, per-worker
                               sequence numbers, episode statistics, counters)

A generation is written completely (each part atomically, with SHA-256 manifests and
fsync) before ``LATEST`` is replaced atomically to name it; older generations are deleted
afterwards. A crash -- including ``kill -9`` -- at any instant therefore leaves ``LATEST``
naming a complete generation, and a restart resumes from it. What is lost is what the
trainer received after that generation was written: at most one checkpoint interval (plus
the time the trainer was down); the per-worker ``seq`` numbers make the loss exact (see
:class:`klsac_ros.training.ingest.SequenceTracker`).

``gen-*/agent`` is a plain ``klsac_core`` checkpoint: ``policy_node`` can deploy it
(``checkpoint:=$(klsac_ros.training.resume.latest_agent_dir(...))``).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from klsac_core.agent import KLSAC
from klsac_core.checkpoint import fsync_dir, read_checkpoint, sign_checkpoint, write_checkpoint
from klsac_core.errors import CheckpointError

__all__ = [
    "LATEST",
    "TRAINER_FILE",
    "Resumed",
    "latest_agent_dir",
    "latest_generation",
    "load_latest",
    "save_generation",
]

LATEST = "LATEST"
TRAINER_FILE = "trainer.json"
_GEN = re.compile(r"^gen-(\d{6,})$")


def _write_latest(root: Path, name: str) -> None:
    tmp = root / f".{LATEST}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(name + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, root / LATEST)
    fsync_dir(root)


def latest_generation(checkpoint_dir: str | Path) -> Path | None:
    """The generation ``LATEST`` names, or None (no checkpoint yet).

    Raises:
        CheckpointError: ``LATEST`` exists but names no generation directory.
    """
    root = Path(checkpoint_dir)
    try:
        name = (root / LATEST).read_text(encoding="utf-8").strip()
    except FileNotFoundError:
        return None
    if not _GEN.match(name) or not (root / name).is_dir():
        raise CheckpointError(f"checkpoint {root}: {LATEST} names {name!r}, which is not a generation")
    return root / name


def latest_agent_dir(checkpoint_dir: str | Path) -> Path | None:
    """``klsac_core`` agent checkpoint of the newest generation (for ``policy_node``)."""
    gen = latest_generation(checkpoint_dir)
    return None if gen is None else gen / "agent"


def save_generation(
    checkpoint_dir: str | Path, agent: KLSAC, trainer_state: Mapping[str, Any], keep: int = 2,
    signing_key: bytes | None = None,
) -> Path:
    """Write generation ``n + 1`` (agent + trainer state), point ``LATEST`` at it, prune.
    With ``signing_key`` the agent checkpoint is signed (``klsac_core.checkpoint``) before
    ``LATEST`` names it, so a policy_node with the key can deploy it.

    Returns:
        The new generation's directory.
    """
    root = Path(checkpoint_dir)
    root.mkdir(parents=True, exist_ok=True)
    try:
        current = latest_generation(root)
    except CheckpointError:
        current = None
    latest_n = int(current.name[4:]) if current is not None else 0
    for p in root.iterdir():  # newer than LATEST: leftovers of a crash while writing
        m = _GEN.match(p.name)
        if m and int(m.group(1)) > latest_n:
            shutil.rmtree(p, ignore_errors=True)
    n = latest_n + 1
    gen = root / f"gen-{n:06d}"
    gen.mkdir()
    agent.save(gen / "agent")
    if signing_key is not None:
        sign_checkpoint(gen / "agent", signing_key)
    state = dict(trainer_state)
    state["saved_wall_time"] = time.time()
    write_checkpoint(gen / "trainer", {TRAINER_FILE: json.dumps(state, indent=1, allow_nan=True).encode()})
    fsync_dir(gen)
    _write_latest(root, gen.name)
    for p in root.iterdir():
        m = _GEN.match(p.name)
        if m and int(m.group(1)) <= n - keep:
            shutil.rmtree(p, ignore_errors=True)
    return gen


@dataclass(frozen=True)
class Resumed:
    """A run restored from a checkpoint.

    Attributes:
        agent: the restored agent (replay buffer included).
        state: the trainer state saved with it (``trainer.json``).
        path: the generation directory.
        age: seconds between the save and now (wall clock).
        skipped: newer generations that could not be read (``name: error``).
    """

    agent: KLSAC
    state: dict[str, Any]
    path: Path
    age: float
    skipped: tuple[str, ...] = ()

    def summary(self) -> str:
        """What a restart says about the resume (and the bound on what was lost)."""
        interval = float(self.state.get("checkpoint_interval", math.nan))
        episodes = self.state.get("episodes", {}).get("episodes", 0)
        text = (
            f"resumed run {self.state['run_id']} from {self.path}: {self.agent.env_steps} transitions "
            f"(replay buffer {len(self.agent.buffer)}), {episodes} episodes, policy v{self.agent.actor_updates}, "
            f"dictionary {len(self.agent.dictionary)} atoms; checkpoint written {self.age:.1f} s ago "
            f"(interval {interval:g} s). Transitions received after it are lost: at most one checkpoint "
            "interval of data (plus the downtime); the exact count per worker is logged when each reconnects."
        )
        if self.skipped:
            text += f" Unreadable newer generations skipped: {'; '.join(self.skipped)}."
        return text


def _load_generation(gen: Path) -> Resumed:
    agent = KLSAC.load(gen / "agent")
    raw = read_checkpoint(gen / "trainer", [TRAINER_FILE])[TRAINER_FILE]
    try:
        state = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"checkpoint {gen}: {TRAINER_FILE} is corrupted ({err})") from err
    if not isinstance(state, dict) or "run_id" not in state:
        raise CheckpointError(f"checkpoint {gen}: {TRAINER_FILE} has no run_id")
    age = max(0.0, time.time() - float(state.get("saved_wall_time", time.time())))
    return Resumed(agent, state, gen, age)


def load_latest(checkpoint_dir: str | Path, fallback: bool = True) -> Resumed | None:
    """Restore the newest generation, or None if there is none.

    Args:
        checkpoint_dir: the run's checkpoint directory.
        fallback: if the generation ``LATEST`` names cannot be read (damaged after the
            fact: atomic writes never leave it half-written), try the older kept ones.

    Raises:
        CheckpointError: no generation can be read (or ``fallback`` is off and the newest
            cannot).
    """
    root = Path(checkpoint_dir)
    try:
        gen = latest_generation(root)
    except CheckpointError:
        if not fallback:
            raise
        gen = None
        candidates = sorted((p for p in root.iterdir() if _GEN.match(p.name)), reverse=True) if root.is_dir() else []
        if not candidates:
            raise
    else:
        if gen is None:
            return None
        candidates = [gen] + sorted(
            (p for p in root.iterdir() if _GEN.match(p.name) and p.name < gen.name), reverse=True
        )
    skipped: list[str] = []
    for cand in candidates if fallback else candidates[:1]:
        try:
            res = _load_generation(cand)
        except CheckpointError as err:
            skipped.append(f"{cand.name}: {err}")
            continue
        return Resumed(res.agent, res.state, res.path, res.age, tuple(skipped))
    raise CheckpointError(f"checkpoint {root}: no readable generation ({'; '.join(skipped)})")
