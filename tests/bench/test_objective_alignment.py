"""The objective-alignment measurement (benchmarks/objective_alignment.py and the return
columns of learning_success.evaluate_policy) against brute force and hand examples."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from learning_success import discounted_returns_to_go, evaluate_policy  # noqa: E402
from objective_alignment import NoisyExpert, spearman  # noqa: E402


@pytest.mark.parametrize("gamma", [0.0, 0.7, 0.99])
def test_returns_to_go_equal_the_double_sum(gamma: float) -> None:
    r = list(np.random.default_rng(3).normal(size=17))
    brute = [sum(gamma ** (k - t) * r[k] for k in range(t, len(r))) for t in range(len(r))]
    assert discounted_returns_to_go(r, gamma) == pytest.approx(brute, rel=1e-12, abs=1e-12)
    assert discounted_returns_to_go([], gamma) == []


def test_spearman_hand_examples_with_ties() -> None:
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # ranks (1.5, 1.5, 3, 4) against (1, 2, 3, 4): Pearson of the ranks by hand
    rx, ry = np.array([1.5, 1.5, 3, 4]), np.array([1, 2, 3, 4.0])
    ref = float(((rx - rx.mean()) * (ry - ry.mean())).sum() / np.sqrt(((rx - rx.mean()) ** 2).sum()
                                                                      * ((ry - ry.mean()) ** 2).sum()))
    assert spearman([5, 5, 7, 9], [1, 2, 3, 4]) == pytest.approx(ref)
    assert np.isnan(spearman([1, 1, 1], [1, 2, 3]))


def test_evaluate_policy_returns_are_the_rollouts_rewards() -> None:
    """The return and value columns against an independent rollout of the same layouts."""
    from ur5_sim_bridge.envs import UR5GraspEnv

    env = UR5GraspEnv()
    gamma, seed0, episodes = 0.7, 5_000, 2
    row = evaluate_policy(env, NoisyExpert(False, 0.0), episodes, seed0, gamma=gamma)
    expert = NoisyExpert(False, 0.0)
    returns, values = [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed0 + i)
        expert.reset()
        rewards, done = [], False
        while not done:
            obs, r, te, tr, info = env.step(expert.predict(obs, True, info))
            rewards.append(r)
            done = te or tr
        returns.append(sum(rewards))
        values += [sum(gamma ** (k - t) * rewards[k] for k in range(t, len(rewards))) for t in range(len(rewards))]
    env.close()
    assert row["place_success"] == 1.0  # the noise-free expert places
    assert row["return"] == pytest.approx(np.mean(returns), rel=1e-9)
    assert row["value_gamma"] == pytest.approx(np.mean(values), rel=1e-9)


def test_noisy_expert_is_seeded_per_episode_and_zero_noise_is_the_expert() -> None:
    obs = np.zeros(15, dtype=np.float32)
    obs[6:9], obs[9:12], obs[12:15] = (0.45, 0.1, 0.3), (0.45, 0.1, 0.02), (0.5, 0.0, 0.02)
    obs[0:6] = (0.0, -1.57, 1.57, -1.57, -1.57, 0.0)

    def actions(std: float, seed: int) -> list[np.ndarray]:
        pol = NoisyExpert(False, std, seed)
        out = []
        for _ in range(3):
            pol.reset()
            out.append(pol.predict(obs, True, {"grasped": False}))
        return out

    a, b, c = actions(0.2, 0), actions(0.2, 0), actions(0.2, 1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[0], a[1])
    clean = actions(0.0, 0)
    from ur5_sim_bridge.envs import ScriptedExpert

    ref = ScriptedExpert().act(obs, {"grasped": False})
    assert np.allclose(clean[0], np.clip(ref, -1, 1))
    assert all(np.all(np.abs(x) <= 1.0) for x in a)
