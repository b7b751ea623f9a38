"""Configuration of training over topics: ``config/trainer.yaml``.

The file has two sections:

* ``klsac:`` -- every hyper-parameter of Algorithm 2, read by
  :func:`klsac_core.config.load_config` into the same :class:`~klsac_core.config.KLSACConfig`
  dataclasses as in-process training (``klsac_core.training.train``);
* ``trainer:`` -- the node's own schedule (:class:`TrainerConfig`): lock-step or
  asynchronous updates, checkpoint interval, weights rate limit, diagnostics period.

ROS parameters of ``trainer_node`` only say where things are (``config_file``,
``checkpoint_dir``, ``workers``, ``env_config``) -- no hyper-parameter is a ROS parameter.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from klsac_core.config import KLSACConfig, config_from_dict, merge_mappings

__all__ = ["TrainerConfig", "load_training_config", "trainer_config_from_dict"]


def _fail(name: str, message: str) -> None:
    raise ValueError(f"trainer.{name}: {message}")


@dataclass(frozen=True)
class TrainerConfig:
    """Schedule of ``trainer_node`` (section ``trainer:``).

    Attributes:
        mode: ``"async"`` -- the trainer thread runs Algorithm 2's updates on its own
            schedule while transitions keep arriving (acting nodes never wait; weights reach
            them when ready). ``"lockstep"`` -- one worker, and the acting node waits for
            the trainer to process each transition (``/klsac/trainer/progress``) before
            its next control step: the run is then exactly the in-process run of
            :func:`klsac_ros.training.reference.train_reference` (bit-for-bit).
        seed: seed of the agent (``KLSAC(..., seed=)``).
        max_backlog: async mode: while more than this many transitions wait in the
            ingestion queue, new ones are stored without an update (the update-to-data
            ratio drops instead of the weights going stale). ``None``: always update
            (exactly one ``agent.observe`` per transition, as in-process).
        drain_batch: transitions taken from the queue per round.
        max_transitions: stop updating (keep ingesting and publishing stats) after this
            many transitions (``None``: no limit). The budget of a bounded training run.
        checkpoint_interval: seconds between periodic checkpoints (0: only at shutdown).
        checkpoint_keep: checkpoint generations kept on disk (>= 1).
        weights_min_interval: minimum seconds between two weights messages (0: publish
            every change). Must be 0 in lock-step mode.
        diagnostics_period: seconds between ``/diagnostics`` messages.
        stats_window: episodes in the running return / success-rate means.
        progress_period: async mode: seconds between progress messages (lock-step: after
            every transition).
    """

    mode: Literal["async", "lockstep"] = "async"
    seed: int = 0
    max_backlog: int | None = 200
    drain_batch: int = 1000
    max_transitions: int | None = None
    checkpoint_interval: float = 30.0
    checkpoint_keep: int = 2
    weights_min_interval: float = 0.0
    diagnostics_period: float = 1.0
    stats_window: int = 20
    progress_period: float = 0.5

    def __post_init__(self) -> None:
        if self.mode not in ("async", "lockstep"):
            _fail("mode", f"must be 'async' or 'lockstep', got {self.mode!r}")
        for name in ("seed", "drain_batch", "checkpoint_keep", "stats_window"):
            v = getattr(self, name)
            lo = 0 if name == "seed" else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                _fail(name, f"must be an integer >= {lo}, got {v!r}")
        for name in ("max_backlog", "max_transitions"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                _fail(name, f"must be null or an integer >= 0, got {v!r}")
        for name in ("checkpoint_interval", "weights_min_interval", "diagnostics_period", "progress_period"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                _fail(name, f"must be a finite number >= 0, got {v!r}")
        if self.diagnostics_period == 0 or self.progress_period == 0:
            _fail("diagnostics_period", "diagnostics_period and progress_period must be > 0")
        if self.mode == "lockstep" and self.weights_min_interval != 0:
            _fail("weights_min_interval", "must be 0 in lockstep mode (every version must reach the actor)")


def trainer_config_from_dict(data: Mapping[str, Any] | None) -> TrainerConfig:
    """Validated :class:`TrainerConfig` from the ``trainer:`` mapping (unknown keys raise)."""
    data = dict(data or {})
    known = {f.name for f in dataclasses.fields(TrainerConfig)}
    for key in data:
        if key not in known:
            _fail(key, f"unknown key (known: {sorted(known)})")
    for key in ("checkpoint_interval", "weights_min_interval", "diagnostics_period", "progress_period"):
        if isinstance(data.get(key), int) and not isinstance(data.get(key), bool):
            data[key] = float(data[key])
    return TrainerConfig(**data)


def load_training_config(
    path: str | Path, overrides: Mapping[str, Any] | None = None
) -> tuple[KLSACConfig, TrainerConfig]:
    """Read a training YAML file: ``klsac_file`` (the learning configuration, a file with a
    ``klsac:`` key, relative to this file: one source shared with in-process training),
    ``klsac:`` (overrides on top of it, or the whole configuration without ``klsac_file``)
    and ``trainer:``; then ``overrides`` of the same shape on top.

    Raises:
        FileNotFoundError: no such file (or no such ``klsac_file``).
        ValueError: bad YAML, unknown key or bad value (message names the dotted field).
    """
    path = Path(path)
    doc = _read_mapping(path, "training config")
    unknown = sorted(set(doc) - {"klsac_file", "klsac", "trainer"})
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {unknown} (known: klsac_file, klsac, trainer)")
    klsac: Mapping[str, Any] = doc.get("klsac") or {}
    if doc.get("klsac_file") is not None:
        if not isinstance(doc["klsac_file"], str):
            raise ValueError(f"{path}: klsac_file: must be a path, got {doc['klsac_file']!r}")
        base_path = path.parent / doc["klsac_file"]
        base = _read_mapping(base_path, "klsac_file")
        if not isinstance(base.get("klsac"), Mapping):
            raise ValueError(f"{base_path}: klsac_file: has no 'klsac' mapping")
        klsac = merge_mappings(base["klsac"], klsac)
    doc = merge_mappings({"klsac": klsac, "trainer": doc.get("trainer") or {}}, overrides or {})
    return config_from_dict(doc["klsac"] or {}), trainer_config_from_dict(doc.get("trainer"))


def _read_mapping(path: Path, what: str) -> dict[str, Any]:
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{what} not found: {path}") from err
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: invalid YAML: {err}") from err
    if not isinstance(doc, Mapping):
        raise ValueError(f"{path}: must be a mapping")
    return dict(doc)
