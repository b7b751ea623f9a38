"""benchmarks/neural_critic.py: KLSAC's loop with a neural critic (the learning issue's
function-class diagnostic).

References: on one-step episodes (every transition terminal) the soft Bellman target is the
scaled reward alone, so the fitted ``Q(s, a)`` must approach ``reward_scale * r(s, a)`` for a
reward written here in closed form; on a two-step chain (``alpha`` ~ 0) it must approach the
discounted sum of the two scaled rewards.
The actor must ascend that critic (its ``_actor_q`` is the MLP's, not the kernel's), and the
same seed must give the same critic."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))


@pytest.fixture(autouse=True)
def _one_thread():  # type: ignore[no-untyped-def]
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # small nets: threads only contend
    yield
    torch.set_num_threads(n)


def _agent(seed: int = 0, gamma: float = 0.7):  # type: ignore[no-untyped-def]
    import gymnasium as gym
    from neural_critic import NeuralCriticKLSAC

    from klsac_core.config import config_from_dict

    cfg = config_from_dict({"critic": {"gamma": gamma, "reward_scale": 0.5},
                                 "actor": {"auto_alpha": False, "alpha": 1e-9, "hidden_sizes": [32, 32]},
                                 "agent": {"warmup_steps": 100000, "obs_bounds": "declared"}})
    obs_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    agent = NeuralCriticKLSAC(obs_space, act_space, cfg, seed=seed, hidden=(64, 64), lr=3e-3, batch_size=128)
    return agent  # the declared [-1, 1] bounds: the normalisation is the identity


def _reward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    return obs[:, 0] + 2.0 * act[:, 1] - act[:, 0] ** 2


def _one_step_episodes(agent, rng: np.random.Generator, n: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """``n`` terminal transitions with uniform states and actions and :func:`_reward`; the states."""
    obs = rng.uniform(-1, 1, (n, 3))
    act = rng.uniform(-1, 1, (n, 2))
    for o, a, r in zip(obs, act, _reward(obs, act)):
        agent.buffer.add(o, a, float(r), o, True, False)
    return obs


def test_terminal_transitions_fit_the_scaled_reward() -> None:
    agent = _agent()
    rng = np.random.default_rng(1)
    _one_step_episodes(agent, rng, 2000)
    for _ in range(1000):
        agent._critic_step()
    test_o = rng.uniform(-1, 1, (500, 3))
    test_a = rng.uniform(-1, 1, (500, 2))
    with torch.no_grad():
        q1, q2, _ = agent._actor_q(torch.as_tensor(test_o, dtype=torch.float32),
                                   torch.as_tensor(test_a, dtype=torch.float32))
    want = 0.5 * _reward(test_o, test_a)
    for q in (q1, q2):
        assert np.sqrt(np.mean((q.numpy() - want) ** 2)) < 0.05 * np.std(want) + 0.02


def test_two_step_chain_fits_the_discounted_sum_and_the_seed_fixes_the_critic() -> None:
    """s0 -(r0 = a_0)-> s1 -(r1 = 1, any action)-> end: ``Q(s1, .) = c``, ``Q(s0, a) = c a_0 +
    gamma c`` with ``c = reward_scale`` (the bootstrap reads ``Q(s1, a')`` for the actor's own
    ``a'``, which the uniform actions at s1 cover)."""
    s0, s1 = np.array([0.5, 0.5, 0.5]), np.array([-0.5, -0.5, -0.5])

    def fitted(seed: int) -> np.ndarray:
        agent = _agent(seed, gamma=0.8)
        rng = np.random.default_rng(4)
        for a in rng.uniform(-1, 1, (300, 2)):
            agent.buffer.add(s1, a, 1.0, s1, True, False)
            agent.buffer.add(s0, a, float(a[0]), s1, False, False)
        for _ in range(800):
            agent._critic_step()
        probe = np.array([[-0.6, 0.0], [0.0, 0.3], [0.6, -0.2]])
        with torch.no_grad():
            q1, _q2, _ = agent._actor_q(torch.as_tensor(np.repeat(s0[None], 3, 0), dtype=torch.float32),
                                        torch.as_tensor(probe, dtype=torch.float32))
        return q1.numpy()

    first = fitted(3)
    np.testing.assert_allclose(first, 0.5 * np.array([-0.6, 0.0, 0.6]) + 0.8 * 0.5, atol=0.08)
    np.testing.assert_array_equal(fitted(3), first)


def test_the_actor_ascends_the_neural_critic() -> None:
    """One actor step with the Q term alone moves the deterministic action up the MLP's
    action gradient (finite differences of the critic, not the agent's own gradient)."""
    agent = _agent()
    rng = np.random.default_rng(2)
    obs = _one_step_episodes(agent, rng, 1000)
    for _ in range(800):
        agent._critic_step()
    s = torch.as_tensor(obs[:256], dtype=torch.float32)

    def q_of_policy() -> float:
        with torch.no_grad():
            a, _ = agent.actor.sample(s, None, deterministic=True)
            q1, q2, _ = agent._actor_q(s, a)
            return float(torch.minimum(q1, q2).mean())

    before = q_of_policy()
    for _ in range(50):
        agent._actor_step()
    assert q_of_policy() > before + 0.05
