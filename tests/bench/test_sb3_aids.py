"""benchmarks/sb3_aids.py: the aided SB3 baselines of the learning comparison.

References: with the aids switched off (Q weight 1, no normalisation, no BC term) one
``train`` call must leave every parameter exactly where SB3's own ``train`` leaves it from
the same state and random streams; with the Q term switched off the actor step must be one
Adam step on the closed-form BC loss ``mean ||a_det(s) - a_E||^2`` (written here, not the
module's)."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

pytest.importorskip("stable_baselines3")


def _env():  # type: ignore[no-untyped-def]
    import gymnasium as gym
    from gymnasium import spaces

    class Box(gym.Env):  # a 5-D state, 3-D action env; only the spaces matter here
        observation_space = spaces.Box(-1.0, 1.0, (5,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            super().reset(seed=seed)
            return np.zeros(5, np.float32), {}

        def step(self, action):  # type: ignore[no-untyped-def]
            return np.zeros(5, np.float32), 0.0, False, False, {}

    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([Box])


def _filled(algo: str, seed: int = 3):  # type: ignore[no-untyped-def]
    from sb3_aids import make_aided
    from stable_baselines3.common.logger import configure

    model = make_aided(algo, _env(), seed)
    model.set_logger(configure(None, []))  # SB3's own train() records to it
    rng = np.random.default_rng(seed)
    for _ in range(64):
        model.replay_buffer.add(rng.uniform(-1, 1, (1, 5)), rng.uniform(-1, 1, (1, 5)), rng.uniform(-1, 1, (1, 3)),
                                rng.normal(size=1), rng.random(1) < 0.1, [{}])
    return model


def _params(model) -> list[th.Tensor]:  # type: ignore[no-untyped-def]
    return [p.detach().clone() for p in model.policy.parameters()]


@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg"])
def test_aids_off_equals_sb3_train(algo: str) -> None:
    from stable_baselines3 import DDPG, SAC, TD3

    upstream = {"sac": SAC, "td3": TD3, "ddpg": DDPG}[algo]
    ours = _filled(algo)
    ours.set_aids(np.zeros((1, 5)), np.zeros((1, 3)), q_weight=1.0, q_normalize=False, bc_weight=0.0, seed=0)
    ref = copy.deepcopy(ours)
    for model, train in ((ours, type(ours).train), (ref, upstream.train)):
        np.random.seed(11)  # noqa: NPY002 - SB3's replay buffer samples from the global stream
        th.manual_seed(11)
        train(model, 6, 16)
    for p, q in zip(_params(ours), _params(ref), strict=True):
        assert th.allclose(p, q, rtol=0.0, atol=1e-7)
    assert any(not th.equal(p, q) for p, q in zip(_params(ours), _params(_filled(algo)), strict=True))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_bc_only_actor_step_is_an_adam_step_on_the_bc_loss(algo: str) -> None:
    model = _filled(algo)
    rng = np.random.default_rng(5)
    demo_obs, demo_act = rng.uniform(-1, 1, (40, 5)), rng.uniform(-0.9, 0.9, (40, 3))
    model.set_aids(demo_obs, demo_act, q_weight=0.0, q_normalize=True, bc_weight=2.0, seed=7)
    actor = copy.deepcopy(model.actor)
    opt = th.optim.Adam(actor.parameters(), lr=model.lr_schedule(1.0))
    opt.load_state_dict(model.actor.optimizer.state_dict())
    idx = th.randint(0, 40, (16,), generator=th.Generator().manual_seed(7))
    obs = th.as_tensor(demo_obs, dtype=th.float32)[idx]
    if algo == "sac":
        mean, _, _ = actor.get_action_dist_params(obs)
        a = th.tanh(mean)
    else:
        a = actor(obs)
    loss = 2.0 * ((a - th.as_tensor(demo_act, dtype=th.float32)[idx]) ** 2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    model.policy_delay = 1 if algo == "td3" else getattr(model, "policy_delay", 1)
    model.train(1, 16)
    for p, q in zip(model.actor.parameters(), actor.parameters(), strict=True):
        assert th.allclose(p, q, atol=1e-6)


def test_pretrain_syncs_the_target_actor() -> None:
    model = _filled("td3")
    model.set_aids(np.ones((8, 5)) * 0.3, np.full((8, 3), 0.5), q_weight=1.0, q_normalize=True, bc_weight=1.0,
                   seed=1)
    loss = model.pretrain(300, 1e-3, 8)
    assert loss < 1e-3
    for p, q in zip(model.actor.parameters(), model.actor_target.parameters(), strict=True):
        assert th.equal(p, q)
