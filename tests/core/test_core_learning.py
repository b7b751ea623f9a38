"""KLSAC learns the point-reaching task (tests/core/point_env.py).

Budget: 80 episodes = 1,600 env steps (400 warm-up), one update (critic solves + actor step)
every 2nd env step after the warm-up. Mean deterministic return over 20 evaluation episodes
must exceed 5.0; a uniform random policy scores ~2.8, the zero action ~3.2 and the greedy
straight-line controller ~17.1. The run is deterministic (fixed seeds): it scores 6.45
(agent and reset seeds 1-4 instead of 0: 6.37, 6.36, 6.03, 7.20; with an update every step,
6.79 and 6.32-7.75, at twice the cost).
"""

from __future__ import annotations

import numpy as np
import pytest
from point_env import PointReachEnv

from klsac_core.agent import KLSAC
from klsac_core.config import config_from_dict
from klsac_core.training import evaluate, train

THRESHOLD = 5.0
RANDOM_POLICY_RETURN = 2.8


class _Uniform:
    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return self.rng.uniform(-1, 1, 2)


@pytest.mark.slow
def test_klsac_learns_point_reaching() -> None:
    cfg = config_from_dict({
        "kernel": {"sigma": 1.0, "mu": 0.05, "max_size": 600, "grow_interval": 200},
        "critic": {"gamma": 0.9},
        "actor": {"update_delay": 1},
        "agent": {"warmup_steps": 400, "update_every": 2},
    })
    env = PointReachEnv()
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)
    before = np.mean([e.episode_return for e in evaluate(PointReachEnv(), agent, 20, seed=500)])
    stats = train(env, agent, 80, seed=0)
    assert len(stats) == 80 and stats[-1].env_steps == 1600
    after = np.mean([e.episode_return for e in evaluate(PointReachEnv(), agent, 20, seed=500)])
    rand = np.mean([e.episode_return for e in evaluate(PointReachEnv(), _Uniform(), 20, seed=500)])
    assert abs(rand - RANDOM_POLICY_RETURN) < 1.0
    assert after > THRESHOLD, f"return {after:.2f} (untrained {before:.2f}, random {rand:.2f})"
