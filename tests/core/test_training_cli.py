"""Training loop stats and the ``klsac`` CLI."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from point_env import ENV_ID, PointReachEnv

from klsac_core.agent import KLSAC
from klsac_core.cli import main
from klsac_core.config import config_from_dict
from klsac_core.policy import ActorPolicy
from klsac_core.training import evaluate, scale_action, train

TINY = {
    "kernel": {"sigma": 1.0, "mu": 0.1, "max_size": 100},
    "critic": {"batch_size": 32},
    "actor": {"hidden_sizes": [16, 16], "batch_size": 32, "update_delay": 2},
    "buffer": {"capacity": 2000},
    "agent": {"warmup_steps": 40},
}


def test_scale_action() -> None:
    space = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 10.0], np.float32))
    np.testing.assert_allclose(scale_action(np.array([-1.0, 1.0]), space), [-2.0, 10.0])
    np.testing.assert_allclose(scale_action(np.array([0.0, 0.0]), space), [0.0, 5.0])
    np.testing.assert_allclose(scale_action(np.array([5.0, -5.0]), space), [2.0, 0.0])


def test_train_episode_stats() -> None:
    env = PointReachEnv()
    agent = KLSAC(env.observation_space, env.action_space, config_from_dict(TINY), seed=0)
    seen = []
    stats = train(env, agent, 4, callback=seen.append)
    assert seen == stats and len(stats) == 4
    assert [s.env_steps for s in stats] == [20, 40, 60, 80]
    assert all(s.length == 20 and s.truncated and not s.terminated for s in stats)
    assert all(isinstance(s.success, bool) for s in stats)
    assert set(stats[-1].final_distances) == {"dist_goal"}
    assert stats[0].updates == 0 and stats[-1].updates == 20
    assert np.isnan(stats[0].critic_residual) and np.isfinite(stats[-1].critic_residual)
    assert stats[-1].dictionary_size == len(agent.dictionary) > 0
    stop = train(env, agent, 5, callback=lambda s: False)
    assert len(stop) == 1


def test_evaluate_is_reproducible() -> None:
    env = PointReachEnv()
    agent = KLSAC(env.observation_space, env.action_space, config_from_dict(TINY), seed=0)
    e1 = evaluate(env, agent, 3, seed=7)
    e2 = evaluate(env, agent, 3, seed=7)
    assert [e.episode_return for e in e1] == [e.episode_return for e in e2]
    with pytest.raises(ValueError, match="action_space"):
        evaluate(gym.make("CartPole-v1"), agent, 1)


def test_cli_train_and_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump({"klsac": TINY}))
    out = tmp_path / "run"
    rc = main(["train", "--env", ENV_ID, "--env-module", "point_env", "--config", str(cfg),
               "--episodes", "4", "--seed", "1", "--out", str(out), "--no-progress"])
    assert rc == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[-1])["env_steps"] == 80
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 4
    pol = ActorPolicy.from_checkpoint(out / "checkpoint")
    assert pol.predict(np.zeros(4)).shape == (2,)
    capsys.readouterr()
    assert main(["eval", "--env", ENV_ID, "--env-module", "point_env", "--checkpoint",
                 str(out / "checkpoint"), "--episodes", "2"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"klsac": {"kernel": {"sigma": -1}}}))
    assert main(["train", "--env", ENV_ID, "--env-module", "point_env", "--config", str(bad),
                 "--episodes", "1", "--out", str(out), "--no-progress"]) == 2
    assert "kernel.sigma" in capsys.readouterr().err
