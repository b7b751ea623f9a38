"""Helpers of the benchmark tests: a small dev-env configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from klsac_bench.config import BenchConfig, bench_config_from_dict

ROOT = Path(__file__).resolve().parents[2]


def dev_config(tmp_path: Path, **overrides: Any) -> BenchConfig:
    """Pendulum stand-in tasks, 1 seed, a few episodes, in-process."""
    data: dict[str, Any] = {
        "name": "dev",
        "runs_dir": str(tmp_path / "runs"),
        "env_imports": ["klsac_bench.devenv"],
        "tasks": [
            {"name": "grasp", "env_id": "klsac_bench/PendulumGraspDev-v0"},
            {"name": "grasp_obstacles", "env_id": "klsac_bench/PendulumGraspObstaclesDev-v0"},
        ],
        "seeds": [0],
        "episodes": 6,
        "reference_episodes": 3,
        "checkpoints": [3],
        "window": {"before": 1, "after": 2},
        "checkpoint_every": 2,
        "workers": 0,
        "plot_smooth": 2,
        "transfer": {"enabled": True, "episodes": 1, "source": "ground_truth"},
        "algorithms": {
            "sac": {"kind": "sb3", "sb3_class": "SAC", "label": "SAC",
                    "kwargs": {"learning_starts": 60, "batch_size": 32}},
            "bmpo": {"kind": "placeholder", "label": "BMPO", "note": "not in SB3"},
            "expert": {"kind": "expert", "label": "Expert"},
            "random": {"kind": "random", "label": "Random"},
        },
    }
    data.update(overrides)
    return bench_config_from_dict(data)


KLSAC_TINY: dict[str, Any] = {
    "kind": "klsac", "label": "KLSAC",
    "kwargs": {"agent": {"warmup_steps": 40}, "kernel": {"max_size": 64},
               "critic": {"batch_size": 32}, "actor": {"batch_size": 32}},
}
