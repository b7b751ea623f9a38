"""Small KLSAC configurations for the training tests (overrides of config/trainer.yaml)."""

from __future__ import annotations

from typing import Any

#: A few seconds of training: warm-up of 5 episodes, small dictionary, frequent actor steps.
TINY: dict[str, Any] = {
    "klsac": {
        "agent": {"warmup_steps": 100},
        "kernel": {"max_size": 150, "grow_interval": 100},
        "critic": {"batch_size": 64},
        "actor": {"hidden_sizes": [64, 64], "batch_size": 64, "update_delay": 2},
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
#: Untrained / random-ish policies score ~1,500 per 20-step episode on klsac/UR5Grasp-v0,
#: the scripted expert ~11,200 (seeds 0-4).
LEARN_THRESHOLD = 3000.0
LEARN_NOTE = ("config/trainer.yaml with warm-up 200, dictionary <= 300 atoms, critic/actor batch 128, "
              "64-64 actor, actor update every 2 critic updates")
