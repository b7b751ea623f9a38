"""Benchmark configuration: the shipped YAML files load, bad keys are rejected."""

from __future__ import annotations

from pathlib import Path

import pytest
from bench_helpers import ROOT

from klsac_bench.config import bench_config_from_dict, load_bench_config
from klsac_bench.errors import BenchConfigError


@pytest.mark.parametrize("name", ["bench.yaml", "bench_tiny.yaml"])
def test_shipped_configs_load(name: str) -> None:
    cfg = load_bench_config(ROOT / "config" / name)
    assert [t.env_id for t in cfg.tasks] == ["klsac/UR5Grasp-v0", "klsac/UR5GraspObstacles-v0"]
    kinds = {a.kind for a in cfg.algorithms}
    assert {"klsac", "sb3", "expert", "random", "placeholder"} <= kinds
    classes = {a.sb3_class for a in cfg.algorithms if a.kind == "sb3"}
    assert classes == {"SAC", "TD3", "DDPG"}
    assert cfg.episode_steps == 20


def test_default_config_is_the_paper_setup() -> None:
    cfg = load_bench_config(ROOT / "config" / "bench.yaml")
    assert len(cfg.seeds) == 5 and 2000 in cfg.checkpoints and 12000 in cfg.checkpoints
    assert cfg.reached_checkpoints() == (500, 1000, 2000)  # 12000 needs a bigger budget
    for name in ("sac", "td3", "ddpg"):
        assert cfg.algo(name).kwargs == {}  # SB3 defaults
    assert cfg.algo("sac_utd10").kwargs["gradient_steps"] >= 10
    assert not cfg.algo("bmpo").runnable


def test_unknown_and_invalid_keys_are_rejected(tmp_path: Path) -> None:
    base = {"tasks": [{"name": "t", "env_id": "x"}],
            "algorithms": {"r": {"kind": "random"}}}
    bench_config_from_dict(base)
    with pytest.raises(BenchConfigError, match="^epsiodes"):
        bench_config_from_dict({**base, "epsiodes": 3})
    with pytest.raises(BenchConfigError, match="^window.before"):
        bench_config_from_dict({**base, "window": {"before": -1, "after": 1}})
    with pytest.raises(BenchConfigError, match="sb3_class"):
        bench_config_from_dict({**base, "algorithms": {"a": {"kind": "sb3", "sb3_class": "PPO"}}})
    with pytest.raises(BenchConfigError, match="^seeds"):
        bench_config_from_dict({**base, "seeds": [1, 1]})
    bad = tmp_path / "bad.yaml"
    bad.write_text("bench: [")
    with pytest.raises(BenchConfigError, match="invalid YAML"):
        load_bench_config(bad)
