"""The shipped policies under models/: each loads through its manifest, is the size of its
task's state, and its provenance names how it was made and what it measured."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from klsac_core.policy import ActorPolicy

MODELS = Path(__file__).resolve().parents[2] / "models"
DIRS = sorted(p for p in MODELS.iterdir() if (p / "policy.safetensors").is_file())


def test_every_model_directory_is_listed() -> None:
    assert {p.name for p in DIRS} >= {"ur5_grasp", "ur5_grasp_obstacles", "ur5_grasp_cell", "ur5_grasp_obstacles_cell"}


@pytest.mark.parametrize("path", DIRS, ids=[p.name for p in DIRS])
def test_shipped_model_loads_and_has_provenance(path: Path) -> None:
    policy = ActorPolicy.from_checkpoint(path)  # verifies the manifest's SHA-256 sums
    prov = json.loads((path / "provenance.json").read_text())
    dim = 21 if "obstacles" in path.name else 15
    assert policy.obs_dim == dim and prov["env"].endswith("Obstacles-v0") == (dim == 21)
    assert prov["command"].startswith(".venv/bin/python benchmarks/learning_success.py") and len(prov["commit"]) == 40
    assert 0.0 <= prov["evaluation"]["place_success"] <= 1.0
    a = policy.predict(np.zeros(dim, dtype=np.float32))
    assert a.shape == (6,) and np.all(np.abs(a) <= 1.0)
    if "_cell" in path.name:  # trained for a cell: randomised worlds, widened state bounds
        assert "--randomize cell" in prov["command"] and "agent.obs_min_span=0.05" in prov["command"]


@pytest.mark.parametrize("path", DIRS, ids=[p.name for p in DIRS])
def test_shipped_model_records_the_world_it_was_trained_in(path: Path) -> None:
    """The provenance's state contract (``env_config``, read by policy_node and the tools)
    is a valid one and agrees with every contract field the training command set; a model
    without the record was trained with no such override (the defaults)."""
    import shlex

    import yaml

    from ur5_sim_bridge.envs.config import STATE_CONTRACT, EnvConfig, with_state_contract

    prov = json.loads((path / "provenance.json").read_text())
    argv = shlex.split(prov["command"])
    sets = dict(argv[i + 1].split("=", 1) for i, a in enumerate(argv) if a == "--env-set")
    cfg = with_state_contract(EnvConfig(), prov.get("env_config"))
    for key in STATE_CONTRACT:
        assert getattr(cfg, key) == (yaml.safe_load(sets[key]) if key in sets else getattr(EnvConfig(), key)), key
