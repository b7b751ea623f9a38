"""Small KLSAC configurations for the training tests (overrides of config/trainer.yaml)."""

from __future__ import annotations

from typing import Any

import numpy as np

#: A few seconds of training: warm-up of 5 episodes, small dictionary, frequent actor steps.
TINY: dict[str, Any] = {
    "klsac": {
        "agent": {"warmup_steps": 100},
        "kernel": {"max_size": 150, "grow_interval": 100},
        "critic": {"batch_size": 64},
        # one actor step per actor update (the recipe takes 10): these tests time the graph,
        # not the learning
        "actor": {"hidden_sizes": [64, 64], "batch_size": 64, "update_delay": 2, "gradient_steps": 1},
        "buffer": {"capacity": 20000},
    },
    "trainer": {"diagnostics_period": 0.2, "progress_period": 0.1},
}


def with_trainer(base: dict[str, Any], **trainer: Any) -> dict[str, Any]:
    """``base`` with keys of its ``trainer`` section replaced."""
    out = {k: dict(v) for k, v in base.items()}
    out["trainer"] = {**out.get("trainer", {}), **trainer}
    return out


#: The learning-curve test and the workers benchmark: a few minutes of training.
LEARN: dict[str, Any] = {
    "klsac": {
        "agent": {"warmup_steps": 200},
        "kernel": {"max_size": 300, "grow_interval": 200},
        "critic": {"batch_size": 128},
        "actor": {"hidden_sizes": [64, 64], "batch_size": 128, "update_delay": 2},
        "buffer": {"capacity": 50000},
    },
    "trainer": {"diagnostics_period": 0.5},
}
#: The stated learning success on klsac/UR5Grasp-v0 with the recipe of config/trainer.yaml
#: (tests/ros_training/test_learning.py, benchmarks/bench_trainer.py): some WINDOW
#: consecutive episodes end on average within APPROACH_DISTANCE [m] of the cube (the
#: paper's Fig. 2 metric) with at most MAX_COLLISIONS of them ending in a table contact.
WINDOW = 25
APPROACH_DISTANCE = 0.22
MAX_COLLISIONS = 0.25
CRITERION_NOTE = (f"{WINDOW} consecutive episodes end on average within {APPROACH_DISTANCE} m of the cube with "
                  f"<= {MAX_COLLISIONS:.0%} table contacts (untrained: ~0.31-0.38 m, ~25 %)")


def first_approach(distance: np.ndarray, collided: np.ndarray, window: int = WINDOW) -> int | None:
    """1-based index of the episode that completes the first ``window`` episodes meeting the
    approach criterion (mean final distance <= APPROACH_DISTANCE, collision share <=
    MAX_COLLISIONS), or None."""
    d = np.asarray(distance, dtype=float)
    c = np.asarray(collided, dtype=float)
    for end in range(window, d.size + 1):
        if d[end - window:end].mean() <= APPROACH_DISTANCE and c[end - window:end].mean() <= MAX_COLLISIONS:
            return end
    return None


def approach_from_history(history: list[dict[str, Any]]) -> int | None:
    """``first_approach`` over a trainer checkpoint's episode history (arrival order)."""
    d = np.array([e["metrics"]["dist_object_gripper"] for e in history])
    c = np.array([e["terminated"] and not e["final_success"] for e in history])
    return first_approach(d, c)
