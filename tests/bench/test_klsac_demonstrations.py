"""The comparison harness runs KLSAC's learning configuration: with agent.demo_episodes the
adapter finds the env's demonstrator (as ``klsac train`` does) and trains after them."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest

from klsac_bench.config import AlgoSpec, TaskSpec, TransferSpec
from klsac_bench.episode_log import RunLog
from klsac_bench.klsac_adapter import find_demonstrator
from klsac_bench.runner import Job, run_job


def test_klsac_with_demonstrations_in_the_harness(tmp_path: Path) -> None:
    pytest.importorskip("ur5_sim_bridge.envs")
    kwargs = {"agent": {"demo_episodes": 3, "demo_noise": 0.1, "warmup_steps": 40},
              "actor": {"bc_weight": 10.0, "bc_pretrain_steps": 20, "hidden_sizes": [32, 32]},
              "kernel": {"max_size": 32}, "critic": {"batch_size": 32}}
    job = Job(task=TaskSpec("grasp", "klsac/UR5Grasp-v0"), algo=AlgoSpec("klsac", "klsac", kwargs=kwargs),
              seed=0, target_episodes=2, episode_steps=20, env_imports=("ur5_sim_bridge.envs",), checkpoint_every=2,
              torch_threads=1, transfer=TransferSpec(enabled=False), run_dir=str(tmp_path / "run"))
    result = run_job(job)
    assert result.ok and result.n_episodes == 2  # the training episodes; the 3 demonstrations come first
    log = RunLog.load(tmp_path / "run" / "log.json")
    assert log.meta["adapter"]["hyperparameters"]["agent"]["demo_episodes"] == 3
    from klsac_core.agent import KLSAC

    agent = KLSAC.load(tmp_path / "run" / log.checkpoint / "agent")  # type: ignore[operator]
    assert agent.demo_episodes == 3 and agent.demo_size > 0


def test_no_demonstrator_names_the_field() -> None:
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match="agent.demo_episodes"):
        find_demonstrator(env)
