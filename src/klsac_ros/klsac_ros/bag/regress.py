"""Policy regression: replay a bag's observations through a checkpoint, compare the actions.

For every recorded decision the checkpoint's ``ActorPolicy.predict(obs)`` (mean action by
default) is compared with what was commanded then, per joint: mean absolute error and
maximum, in action units (``[-1, 1]``) and in radians (``x max_joint_step``). Sources of
``(observation, recorded action)`` pairs:

``increments``
    ``/klsac/policy/command`` (``klsac_interfaces/JointIncrement``): the observation the
    actor saw and its raw action;
``transitions``
    ``klsac_interfaces/Transition`` messages;
``topics``
    observations rebuilt from the raw topics, actions recovered from the UR commands
    (see :mod:`klsac_ros.bag.dataset`) - works for bags of any controller, e.g. the
    scripted expert or a human teleoperator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .dataset import (
    ACTION_DIM,
    INCREMENT_TYPE,
    TRANSITION_TYPE,
    from_raw_topics,
    from_transition_messages,
)
from .errors import BagError, MissingTopicError, TaskMismatchError
from .reader import BagReader

__all__ = [
    "RegressionReport",
    "collect_pairs",
    "compare_actions",
    "regress",
    "format_report",
    "run_regress",
]

JOINT_NAMES = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
    "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)


@dataclass
class RegressionReport:
    """Per-joint differences between a checkpoint's actions and a bag's recorded actions."""

    bag: str
    checkpoint: str
    source: str
    samples: int
    obs_dim: int
    max_joint_step: float
    per_joint: dict[str, dict[str, float]] = field(default_factory=dict)
    overall: dict[str, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _topics_of(reader: BagReader, msgtype: str) -> list[str]:
    return sorted(t.name for t in reader.topics.values() if t.msgtype == msgtype)


def collect_pairs(
    reader: BagReader, source: str, env_config: Any
) -> tuple[NDArray[np.float64], NDArray[np.float64], str, list[str]]:
    """``(observations (N, D), recorded actions (N, 6), source used, problems)``.

    Raises:
        MissingTopicError: the chosen source's topics are not in the bag.
        TaskMismatchError: observations of different sizes.
    """
    problems: list[str] = []
    if source == "auto":
        if _topics_of(reader, INCREMENT_TYPE):
            source = "increments"
        elif _topics_of(reader, TRANSITION_TYPE):
            source = "transitions"
        else:
            source = "topics"
    if source == "increments":
        topics = _topics_of(reader, INCREMENT_TYPE)
        if not topics:
            raise MissingTopicError(f"bag {reader.path} has no {INCREMENT_TYPE} topic")
        obs_rows, act_rows, dims = [], [], set()
        for stored in reader.messages(topics):
            msg = reader.decode(stored)
            obs = np.asarray(msg.observation, dtype=np.float64)
            act = np.asarray(msg.action, dtype=np.float64)
            if act.shape != (ACTION_DIM,) or obs.ndim != 1 or not obs.size:
                problems.append(f"{stored.topic}: decision without observation/action skipped")
                continue
            dims.add(obs.size)
            obs_rows.append(obs)
            act_rows.append(act)
        if len(dims) > 1:
            raise TaskMismatchError(f"bag {reader.path} mixes observation sizes {sorted(dims)}")
        if not obs_rows:
            return np.zeros((0, 0)), np.zeros((0, ACTION_DIM)), source, problems
        return np.asarray(obs_rows), np.asarray(act_rows), source, problems
    if source == "transitions":
        data, report = from_transition_messages(reader)
    elif source == "topics":
        data, report = from_raw_topics(reader, env_config)
    else:
        raise BagError(f"unknown source {source!r}")
    return (data.observations.astype(np.float64), data.actions.astype(np.float64), source,
            report.problems)


def compare_actions(
    predicted: NDArray[np.float64], recorded: NDArray[np.float64], max_joint_step: float
) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """Per-joint and overall MAE / max absolute difference (action units and radians)."""
    diff = np.abs(np.asarray(predicted, np.float64) - np.asarray(recorded, np.float64))
    per_joint = {}
    for j, name in enumerate(JOINT_NAMES):
        col = diff[:, j]
        per_joint[name] = {
            "mae": float(col.mean()), "max": float(col.max()),
            "mae_rad": float(col.mean() * max_joint_step), "max_rad": float(col.max() * max_joint_step),
        }
    overall = {
        "mae": float(diff.mean()), "max": float(diff.max()),
        "mae_rad": float(diff.mean() * max_joint_step), "max_rad": float(diff.max() * max_joint_step),
        "rmse": float(np.sqrt(np.mean(diff**2))),
    }
    return per_joint, overall


def regress(
    bag: str | Path,
    checkpoint: str | Path,
    *,
    env_config: Any = None,
    source: str = "auto",
    deterministic: bool = True,
    policy: Any = None,
) -> RegressionReport:
    """Compare ``checkpoint``'s actions with those recorded in ``bag``.

    Args:
        bag: the bag.
        checkpoint: ``klsac_core`` checkpoint directory (``ActorPolicy.from_checkpoint``).
        env_config: ``EnvConfig`` of the run (default: defaults) - action scale, bounds.
        source: ``auto``, ``increments``, ``transitions`` or ``topics``.
        deterministic: compare the mean action (else a sample).
        policy: an already loaded policy with ``predict(obs)`` and ``obs_dim`` (tests).

    Raises:
        TaskMismatchError: the checkpoint's observation size differs from the bag's.
        MissingTopicError, BagCorruptError, ...: the bag lacks the data (named).
    """
    if env_config is None:
        from ur5_sim_bridge.envs.config import EnvConfig

        env_config = EnvConfig()
    if policy is None:
        from klsac_core.policy import ActorPolicy

        policy = ActorPolicy.from_checkpoint(checkpoint)
    with BagReader(bag) as reader:
        obs, recorded, used, problems = collect_pairs(reader, source, env_config)
    step = float(env_config.max_joint_step)
    report = RegressionReport(str(bag), str(checkpoint), used, int(obs.shape[0]),
                              int(obs.shape[1]) if obs.size else 0, step, problems=list(problems))
    if not obs.shape[0]:
        raise BagError(f"bag {bag}: no (observation, action) pair from source {used}")
    if obs.shape[1] != int(policy.obs_dim):
        raise TaskMismatchError(
            f"checkpoint {checkpoint} takes {policy.obs_dim}-D observations, bag {bag} holds "
            f"{obs.shape[1]}-D ones (recorded from a different task?)"
        )
    predicted = np.asarray(policy.predict(obs.astype(np.float32), deterministic=deterministic))
    report.per_joint, report.overall = compare_actions(predicted, np.clip(recorded, -1, 1), step)
    return report


def format_report(report: RegressionReport) -> str:
    """Text table of a report."""
    lines = [
        f"policy regression: {report.checkpoint} on {report.bag}",
        f"  source {report.source}, {report.samples} decisions, {report.obs_dim}-D observations, "
        f"max_joint_step {report.max_joint_step} rad",
        f"  {'joint':<22}{'MAE':>9}{'max':>9}{'MAE rad':>10}{'max rad':>10}",
    ]
    for name, row in report.per_joint.items():
        lines.append(f"  {name:<22}{row['mae']:>9.4f}{row['max']:>9.4f}{row['mae_rad']:>10.4f}"
                     f"{row['max_rad']:>10.4f}")
    o = report.overall
    lines.append(f"  {'all':<22}{o['mae']:>9.4f}{o['max']:>9.4f}{o['mae_rad']:>10.4f}{o['max_rad']:>10.4f}")
    lines += [f"  problem: {p}" for p in report.problems]
    return "\n".join(lines)


def run_regress(
    bag: str | Path,
    checkpoint: str | Path,
    *,
    env_config_path: str | Path | None = None,
    source: str = "auto",
    json_path: str | Path | None = None,
    max_mae: float | None = None,
    deterministic: bool = True,
) -> int:
    """CLI ``regress``: print the table (and JSON), exit 1 if a joint's MAE > ``max_mae``."""
    from .offline import load_env_config_or_default

    report = regress(bag, checkpoint, env_config=load_env_config_or_default(env_config_path),
                     source=source, deterministic=deterministic)
    print(format_report(report))
    if json_path is not None:
        Path(json_path).write_text(json.dumps(report.to_dict(), indent=2))
    if max_mae is not None:
        worst = max(row["mae"] for row in report.per_joint.values())
        if worst > max_mae:
            print(f"FAIL: worst per-joint MAE {worst:.4f} > {max_mae}")
            return 1
        print(f"OK: worst per-joint MAE {worst:.4f} <= {max_mae}")
    return 0
