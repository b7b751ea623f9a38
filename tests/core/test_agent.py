"""KLSAC agent (Algorithm 2): inputs, determinism, checkpoints, inference policy."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from point_env import PointReachEnv

from klsac_core.agent import KLSAC, UpdateStats
from klsac_core.config import config_from_dict
from klsac_core.errors import CheckpointError
from klsac_core.policy import ActorPolicy
from klsac_core.training import train

SMALL = {
    "kernel": {"sigma": 1.0, "mu": 0.1, "max_size": 200, "grow_interval": 40},
    "critic": {"batch_size": 64, "gamma": 0.9},
    "actor": {"hidden_sizes": [32, 32], "batch_size": 64, "update_delay": 2},
    "buffer": {"capacity": 5000},
    "agent": {"warmup_steps": 60},
}


def _agent(seed: int = 0, **over: dict) -> KLSAC:
    cfg = {k: dict(v) for k, v in SMALL.items()}
    for k, v in over.items():
        cfg[k].update(v)
    env = PointReachEnv()
    return KLSAC(env.observation_space, env.action_space, config_from_dict(cfg), seed=seed)


def _env_steps(obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the point env itself does with action ``act[i]`` from state ``obs[i]``: the next
    states and rewards (the reference of the lookahead tests)."""
    env = PointReachEnv()
    nxt, rew = [], []
    for o, a in zip(obs, act):
        env._pos, env._goal, env._t = o[:2].copy(), o[2:].copy(), 0
        o2, r, *_ = env.step(a)
        nxt.append(o2)
        rew.append(r)
    return np.array(nxt), np.array(rew)


def _params(agent: KLSAC) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in agent.actor.parameters()]


def test_predict_shapes_and_range() -> None:
    agent = _agent()
    a = agent.predict(np.zeros(4))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    b = agent.predict(np.zeros((5, 4)), deterministic=False)
    assert b.shape == (5, 2) and np.all(np.abs(b) <= 1)


@pytest.mark.parametrize(
    "obs,match", [(np.zeros(3), "obs"), (np.zeros((2, 5)), "obs"), (np.array([0, np.nan, 0, 0]), "NaN"),
                  (np.zeros((1, 2, 4)), "obs")])
def test_predict_bad_input(obs: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _agent().predict(obs)


def test_observe_bad_input_and_early_update() -> None:
    agent = _agent()
    with pytest.raises(ValueError, match="action"):
        agent.observe(np.zeros(4), np.array([2.0, 0.0]), 0.0, np.zeros(4), False, False)
    with pytest.raises(ValueError, match="reward"):
        agent.observe(np.zeros(4), np.zeros(2), float("nan"), np.zeros(4), False, False)
    with pytest.raises(ValueError, match="next_obs"):
        agent.observe(np.zeros(4), np.zeros(2), 0.0, np.zeros(3), False, False)
    with pytest.raises(ValueError, match="dictionary"):
        agent.update()
    with pytest.raises(ValueError, match="observation_space"):
        KLSAC(gym.spaces.Discrete(3), gym.spaces.Box(-1, 1, (2,)))
    with pytest.raises(ValueError, match="action_space"):
        KLSAC(gym.spaces.Box(-1, 1, (2,)), gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_train_twice_same_seed_is_identical() -> None:
    runs = []
    for _ in range(2):
        agent = _agent(seed=3)
        stats = train(PointReachEnv(), agent, 8, seed=11)
        runs.append((stats, agent))
    (s1, a1), (s2, a2) = runs
    assert [(s.episode_return, s.critic_residual, s.dictionary_size, s.alpha) for s in s1] == \
           [(s.episode_return, s.critic_residual, s.dictionary_size, s.alpha) for s in s2]
    assert a1.actor_updates > 0 and len(a1.dictionary) > 0
    for w1, w2 in zip(a1.w + a1.w_bar, a2.w + a2.w_bar):
        np.testing.assert_array_equal(w1, w2)
    for p1, p2 in zip(_params(a1), _params(a2)):
        np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(a1.predict(np.ones(4) * 0.3, deterministic=False),
                                  a2.predict(np.ones(4) * 0.3, deterministic=False))
    # a different seed gives a different run
    other = _agent(seed=4)
    train(PointReachEnv(), other, 8, seed=11)
    assert not np.array_equal(other.w[0][:5], a1.w[0][:5]) or len(other.w[0]) != len(a1.w[0])


def _script(n: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        o, o2 = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
        out.append((o, rng.uniform(-1, 1, 2), float(rng.random()), o2, False, (i + 1) % 20 == 0))
    return out


def _continue(agent: KLSAC, script: list[tuple]) -> list:
    trace = []
    for t in script:
        st = agent.observe(*t)
        if st is not None:  # NaN-free fingerprint (NaN != NaN)
            vals = (st.critic_residual, st.q_mean, st.actor_loss, st.alpha, st.dictionary_size)
            trace.append(tuple(None if isinstance(v, float) and np.isnan(v) else v for v in vals))
        trace.append(tuple(agent.predict(t[0], deterministic=False)))
    return trace


@pytest.mark.parametrize("data", ["batch", "buffer"])
def test_checkpoint_round_trip_resumes_identically(tmp_path: Path, data: str) -> None:
    agent = _agent(seed=5, critic={"data": data, "buffer_solve_interval": 3})
    train(PointReachEnv(), agent, 6, seed=1)
    agent.save(tmp_path / "ck")
    agent.save(tmp_path / "ck")  # overwriting an existing checkpoint is atomic too
    loaded = KLSAC.load(tmp_path / "ck")
    assert loaded.env_steps == agent.env_steps and len(loaded.buffer) == len(agent.buffer)
    np.testing.assert_array_equal(loaded.dictionary.atoms, agent.dictionary.atoms)
    np.testing.assert_array_equal(loaded.dictionary.kernel_inverse, agent.dictionary.kernel_inverse)
    script = _script(70, seed=9)
    assert _continue(agent, script) == _continue(loaded, script)
    for w1, w2 in zip(agent.w + agent.w_bar, loaded.w + loaded.w_bar):
        np.testing.assert_array_equal(w1, w2)
    for p1, p2 in zip(_params(agent), _params(loaded)):
        np.testing.assert_array_equal(p1, p2)


def test_corrupted_and_missing_checkpoint(tmp_path: Path) -> None:
    agent = _agent()
    train(PointReachEnv(), agent, 4, seed=0)
    ck = agent.save(tmp_path / "ck")
    with pytest.raises(CheckpointError, match="not found"):
        KLSAC.load(tmp_path / "nothing")
    data = bytearray((ck / "arrays.safetensors").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (ck / "arrays.safetensors").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"arrays\.safetensors is corrupted"):
        KLSAC.load(ck)
    (ck / "buffer.safetensors").unlink()
    with pytest.raises(CheckpointError, match="missing"):
        KLSAC.load(ck)
    (ck / "manifest.json").write_text("{broken")
    with pytest.raises(CheckpointError, match="manifest"):
        ActorPolicy.from_checkpoint(ck)


def test_actor_policy_matches_agent_and_serialises(tmp_path: Path) -> None:
    agent = _agent()
    train(PointReachEnv(), agent, 6, seed=2)
    agent.save(tmp_path / "ck")
    pol = ActorPolicy.from_checkpoint(tmp_path / "ck")
    assert pol.version == agent.actor_updates > 0
    obs = np.random.default_rng(0).uniform(-1, 1, (10, 4))
    np.testing.assert_allclose(pol.predict(obs), agent.predict(obs), atol=1e-6)
    back = ActorPolicy.from_state_bytes(pol.state_bytes())
    np.testing.assert_array_equal(back.predict(obs), pol.predict(obs))
    assert back.version == pol.version
    with pytest.raises(ValueError, match="policy bytes"):
        ActorPolicy.from_state_bytes(b"garbage-bytes")
    with pytest.raises(ValueError, match="obs"):
        pol.predict(np.zeros(5))


def test_truncation_bootstraps_termination_does_not() -> None:
    agent = _agent(critic={"gamma": 0.9})
    script = _script(60, seed=1)
    for t in script:
        agent.observe(*t)
    agent.buffer.terminated[:] = False
    agent.buffer.truncated[:] = True
    agent.buffer.terminated[0] = True
    phi, m, y = agent._critic_terms(np.array([0, 1]), 0)
    np.testing.assert_array_equal(m[0], phi[0])  # terminated: no gamma * phi(c') term
    assert np.abs(m[1] - phi[1]).max() > 1e-6  # truncated: bootstraps
    np.testing.assert_allclose(y[0], 0.0 + agent.buffer.reward[0] * agent.config.critic.reward_scale)


def test_grow_mode_pads_and_resolves() -> None:
    agent = _agent(kernel={"grow_interval": 20, "max_size": 500, "mu": 0.05})
    sizes = []
    for t in _script(200, seed=4):
        st = agent.observe(*t)
        if isinstance(st, UpdateStats):
            sizes.append(st.dictionary_size)
            assert all(len(w) == st.dictionary_size for w in agent.w + agent.w_bar)
    assert sizes[-1] > sizes[0]
    once = _agent(kernel={"dictionary": "once", "mu": 0.05, "max_size": 500})
    for t in _script(200, seed=4):
        once.observe(*t)
    assert len(once.dictionary) == sizes[0]
    x = torch.zeros(3, 4)
    q1, q2 = agent.q_values_torch(x, torch.zeros(3, 2))
    assert q1.shape == (3,) and torch.isfinite(q2).all()


class _WideBoxPointEnv(PointReachEnv):
    """The point task declared inside a box 50x wider than the region it visits."""

    def __init__(self) -> None:
        super().__init__()
        self.observation_space = gym.spaces.Box(-50.0, 50.0, shape=(4,), dtype=np.float64)


def test_obs_bounds_data_fits_every_dimension_from_warmup(tmp_path: Path) -> None:
    """``agent.obs_bounds: data``: after warm-up the normaliser spans the warm-up data
    (min/max widened by the margin, computed here with plain numpy), not the declared box;
    the bounds survive a checkpoint and the exported policy uses them."""
    env = _WideBoxPointEnv()
    cfg = {k: dict(v) for k, v in SMALL.items()}
    cfg["agent"].update(obs_bounds="data", obs_bound_margin=0.25)
    agent = KLSAC(env.observation_space, env.action_space, config_from_dict(cfg), seed=0)
    declared = _agent()  # same data, declared bounds
    train(env, agent, 4, seed=1)
    assert agent.warmed_up
    n = agent.config.agent.warmup_steps
    data = np.concatenate([agent.buffer.obs[:n], agent.buffer.next_obs[:n]])
    lo, hi = data.min(axis=0), data.max(axis=0)
    span = hi - lo
    np.testing.assert_allclose(agent.obs_normalizer.low, lo - 0.25 * span)
    np.testing.assert_allclose(agent.obs_normalizer.high, hi + 0.25 * span)
    assert np.all(agent.obs_normalizer.high - agent.obs_normalizer.low < 10.0)  # not +-50
    # a state at the data's centre maps to 0, its edge to +-1/(1 + 2 * margin)
    mid = 0.5 * (lo + hi)
    np.testing.assert_allclose(agent._norm_obs(mid[None]), 0.0, atol=1e-12)
    np.testing.assert_allclose(agent._norm_obs(hi[None]), 1.0 / 1.5, atol=1e-12)
    agent.save(tmp_path / "ck")
    back = KLSAC.load(tmp_path / "ck")
    np.testing.assert_array_equal(back.obs_normalizer.low, agent.obs_normalizer.low)
    pol = ActorPolicy.from_checkpoint(tmp_path / "ck")
    obs = np.random.default_rng(3).uniform(-1, 1, (8, 4))
    np.testing.assert_allclose(pol.predict(obs), agent.predict(obs), atol=1e-6)
    # the declared mode keeps the declared box
    train(PointReachEnv(), declared, 4, seed=1)
    np.testing.assert_array_equal(declared.obs_normalizer.low, -np.ones(4))


def test_obs_min_span_widens_a_constant_dimension_only() -> None:
    """``agent.obs_min_span``: a dimension constant in the data gets a range of exactly
    ``min_span`` about its value (1 mm off it is 2 mm / min_span, not +-1); a dimension whose
    fitted range is wider keeps it (plain numpy reference)."""
    from klsac_core.normalization import BoxNormalizer

    rng = np.random.default_rng(0)
    data = np.column_stack([rng.uniform(-0.3, 0.4, 200), np.full(200, 0.02), 0.02 + rng.uniform(0, 0.01, 200)])
    plain, wide = (BoxNormalizer(np.full(3, -np.inf), np.full(3, np.inf), "obs") for _ in range(2))
    plain.fit(data, 0.1)
    wide.fit(data, 0.1, min_span=0.05)
    lo, hi = data.min(axis=0), data.max(axis=0)
    span = hi - lo
    np.testing.assert_allclose([wide.low[0], wide.high[0]], [lo[0] - 0.1 * span[0], hi[0] + 0.1 * span[0]])
    np.testing.assert_allclose([wide.low[1], wide.high[1]], [0.02 - 0.025, 0.02 + 0.025])
    mid2 = 0.5 * (lo[2] + hi[2])
    np.testing.assert_allclose([wide.low[2], wide.high[2]], [mid2 - 0.025, mid2 + 0.025])
    x = np.array([[0.0, 0.021, 0.02]])
    assert plain.normalize(x)[0, 1] == 1.0  # saturated by a millimetre
    assert wide.normalize(x)[0, 1] == pytest.approx(0.001 / 0.025)
    np.testing.assert_allclose(wide.normalize(data)[:, 1], 0.0, atol=1e-12)  # the data itself: at the centre
    with pytest.raises(ValueError, match="agent.obs_min_span"):
        config_from_dict({"agent": {"obs_min_span": -1.0}})


def test_obs_bounds_rejects_unknown_mode() -> None:
    with pytest.raises(ValueError, match="agent.obs_bounds"):
        config_from_dict({"agent": {"obs_bounds": "tight"}})


def test_terminal_weight_equals_repeating_the_terminal_transitions() -> None:
    """critic.terminal_weight k is weighted least squares: with gamma 0 (no bootstrap, so
    the next-action samples do not enter) it must give the weights of an unweighted solve
    on a buffer holding every terminal transition k times, on the same dictionary."""
    rng = np.random.default_rng(3)
    n, k = 300, 4
    obs = rng.uniform(-1, 1, size=(n, 4))
    act = rng.uniform(-1, 1, size=(n, 2))
    rew = rng.normal(size=n)
    term = rng.random(n) < 0.1
    crit = {"gamma": 0.0, "data": "buffer", "ridge": 1e-10, "window": None}
    weighted = _agent(critic={**crit, "terminal_weight": float(k)})
    repeated = _agent(critic=crit)
    for i in range(n):
        for _ in range(k if term[i] else 1):
            repeated.buffer.add(obs[i], act[i], rew[i], obs[i], bool(term[i]), False)
        weighted.buffer.add(obs[i], act[i], rew[i], obs[i], bool(term[i]), False)
    weighted.build_dictionary()
    repeated.obs_normalizer = weighted.obs_normalizer
    repeated.dictionary.load_state_arrays(**weighted.dictionary.state_arrays())
    for a in (weighted, repeated):
        a._resize_weights()
    w_k, _, _, _ = weighted._solve_critic(0)
    w_1, _, _, _ = repeated._solve_critic(0)
    phi = weighted.dictionary.features(weighted._sa(obs, act))
    # the fitted Q on the data (the weights themselves are ill-conditioned at this ridge)
    np.testing.assert_allclose(phi @ w_k, phi @ w_1, rtol=1e-4, atol=1e-4)  # ill-conditioned at ridge 1e-10
    plain = _agent(critic=crit)
    for i in range(n):
        plain.buffer.add(obs[i], act[i], rew[i], obs[i], bool(term[i]), False)
    plain.obs_normalizer = weighted.obs_normalizer
    plain.dictionary.load_state_arrays(**weighted.dictionary.state_arrays())
    plain._resize_weights()
    q_plain = phi @ plain._solve_critic(0)[0]
    assert np.max(np.abs(q_plain - phi @ w_k)[term]) > 1e-2  # the weight does something, on terminal rows


@pytest.mark.parametrize("q_action", ["mean", "sample"])
def test_actor_q_term_is_taken_where_q_action_says(q_action: str) -> None:
    """``actor.q_action: mean`` (TD3+BC): the Eq. (20) term is ``-Q(s, tanh(mean(s)))``, the
    action ``predict(deterministic=True)`` returns; ``sample`` (the paper) is not."""
    agent = _agent(actor={"q_action": q_action, "auto_alpha": False, "alpha": 1e-12, "update_delay": 1})
    train(PointReachEnv(), agent, 6, seed=3)
    assert agent.critic_updates > 0
    state = agent.rng.bit_generator.state
    idx = agent.rng.integers(0, len(agent.buffer), size=agent.config.actor.batch_size)
    obs = agent.buffer.obs[idx]
    act = np.stack([agent.predict(o, deterministic=True) for o in obs])  # the deployed action
    with torch.no_grad():
        q1, q2 = agent.q_values_torch(torch.as_tensor(agent.obs_normalizer.normalize(obs), dtype=torch.float32),
                                      torch.as_tensor(act, dtype=torch.float32), agent.config.critic.actor_weights)
    ref = -float(torch.minimum(q1, q2).mean())
    agent.rng.bit_generator.state = state
    loss = agent._actor_step()[0]
    if q_action == "mean":
        assert loss == pytest.approx(ref, rel=1e-4, abs=1e-6)
    else:
        assert abs(loss - ref) > 1e-3 * max(abs(ref), 1e-3)


@pytest.mark.parametrize("entropy", ["squashed", "gaussian"])
def test_entropy_mode_sets_the_entropy_and_the_temperature_direction(entropy: str) -> None:
    """An actor whose means saturate the tanh (|mean| = 4) with std 1: its squashed entropy is
    far below the target -|A| = -2, its Gaussian entropy (2 (log 1 + 0.5 log(2 pi e)) = 2.84)
    far above. ``_actor_step`` reports the mode's entropy (closed form for ``gaussian``,
    Monte Carlo of torch's TransformedDistribution for ``squashed``) and the temperature
    moves the way that entropy says: up for ``squashed``, down for ``gaussian``."""
    from torch.distributions import Normal, TransformedDistribution
    from torch.distributions.transforms import TanhTransform

    agent = _agent(actor={"entropy": entropy, "batch_size": 4096, "update_delay": 1})
    train(PointReachEnv(), agent, 4, seed=3)
    with torch.no_grad():  # mean +-4, log std 0 everywhere
        agent.actor.head.weight.zero_()
        agent.actor.head.bias.copy_(torch.tensor([4.0, -4.0, 0.0, 0.0]))
    agent.actor_optimizer = torch.optim.SGD(agent.actor.parameters(), lr=0.0)  # isolate the temperature
    agent.alpha_optimizer = torch.optim.SGD([agent.log_alpha], lr=1e-3)  # no momentum from the training
    before = agent.alpha
    reported = agent._actor_step()[2]
    if entropy == "gaussian":
        assert reported == pytest.approx(2 * 0.5 * np.log(2 * np.pi * np.e), abs=0.05)
        assert agent.alpha < before
    else:
        dist = TransformedDistribution(Normal(torch.tensor([4.0, -4.0]), torch.ones(2)), [TanhTransform()])
        x = dist.sample((200_000,)).clamp(-1 + 1e-7, 1 - 1e-7)
        ref = float(-dist.log_prob(x).sum(-1).mean())
        assert ref < -2 - 4  # far below the target
        assert reported == pytest.approx(ref, abs=0.3)
        assert agent.alpha > before


def test_init_std_starts_every_state_there_and_keeps_the_mean() -> None:
    ref, agent = _agent(seed=4), _agent(seed=4, actor={"init_std": 0.1})
    obs = torch.rand(64, agent.obs_dim) * 2 - 1
    with torch.no_grad():
        m_ref, _ = ref.actor(obs)
        mean, log_std = agent.actor(obs)
    assert torch.equal(mean, m_ref)  # the mean rows keep the seeded initialisation
    np.testing.assert_allclose(log_std.exp().numpy(), 0.1, rtol=1e-6)
    with pytest.raises(ValueError, match="actor.init_std"):
        _agent(actor={"init_std": 0.0})
    with pytest.raises(ValueError, match="actor.init_std"):  # outside the log-std clamp: no silent clip
        _agent(actor={"init_std": 100.0})


def test_bad_entropy_mode_names_the_field() -> None:
    with pytest.raises(ValueError, match="actor.entropy"):
        _agent(actor={"entropy": "tanh"})


def test_lookahead_actor_term_is_the_model_reward_plus_the_critic_at_the_stepped_state() -> None:
    """``actor.lookahead``: the Eq. (20) term is ``-(reward_scale r + gamma min Q(s', tanh(mean(s'))))``
    where ``(s', r)`` is what the environment itself does with the action (reference: the
    env stepped from each state, the agent's own critic and policy at the stepped state)."""
    agent = _agent(actor={"q_action": "mean", "auto_alpha": False, "alpha": 1e-12, "update_delay": 1,
                          "lookahead": "point_env:lookahead_model"})
    train(PointReachEnv(), agent, 6, seed=3)
    assert agent.critic_updates > 0
    state = agent.rng.bit_generator.state
    idx = agent.rng.integers(0, len(agent.buffer), size=agent.config.actor.batch_size)
    obs = agent.buffer.obs[idx]
    act = np.stack([agent.predict(o, deterministic=True) for o in obs])
    nxt, rew = _env_steps(obs, act)
    a2 = np.stack([agent.predict(o, deterministic=True) for o in nxt])
    with torch.no_grad():
        q1, q2 = agent.q_values_torch(torch.as_tensor(agent.obs_normalizer.normalize(nxt), dtype=torch.float32),
                                      torch.as_tensor(a2, dtype=torch.float32), agent.config.critic.actor_weights)
    cfg = agent.config.critic
    ref = -float(np.mean(cfg.reward_scale * np.array(rew) + cfg.gamma * torch.minimum(q1, q2).numpy()))
    agent.rng.bit_generator.state = state
    loss = agent._actor_step()[0]
    assert loss == pytest.approx(ref, rel=1e-4, abs=1e-5)


def test_lookahead_continuation_discounts_the_critics_part() -> None:
    """A model that also returns the continuation probability ``c``: the actor's term is
    ``reward_scale r + gamma c min Q(s', a')``; with ``c = 0`` (every step ends the episode)
    it is the scaled model reward alone (reference: the point env's own reward)."""
    agent = _agent(actor={"q_action": "mean", "auto_alpha": False, "alpha": 1e-12, "update_delay": 1,
                          "lookahead": "point_env:lookahead_model_ending"})
    train(PointReachEnv(), agent, 6, seed=3)
    obs = agent.buffer.obs[:32]
    act = np.stack([agent.predict(o, deterministic=True) for o in obs])
    _, rew = _env_steps(obs, act)
    obs_n = torch.as_tensor(agent.obs_normalizer.normalize(obs), dtype=torch.float32)
    with torch.no_grad():
        q1, q2, _ = agent._actor_q(obs_n, torch.as_tensor(act, dtype=torch.float32))
    np.testing.assert_allclose(q1.numpy(), agent.config.critic.reward_scale * np.array(rew), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(q2.numpy(), q1.numpy())


@pytest.mark.parametrize("next_action", ["fixed", "policy"])
def test_lookahead_gradient_holds_the_next_action_fixed_or_follows_the_policy(next_action: str) -> None:
    """``actor.lookahead_next``: the actor's gradient of ``-(reward_scale r + gamma min Q(s',
    a'))`` against central finite differences in the actor's mean-head bias, with ``a'`` the
    frozen actor's action at ``s'`` (``fixed``) or the perturbed actor's (``policy``); the
    env itself steps ``s -> s'``. Each mode matches its own reference and not the other's."""
    import copy

    agent = _agent(actor={"q_action": "mean", "auto_alpha": False, "alpha": 1e-12, "update_delay": 1,
                          "lookahead": "point_env:lookahead_model", "lookahead_next": next_action})
    train(PointReachEnv(), agent, 6, seed=3)
    obs = agent.buffer.obs[:64]
    obs_n = torch.as_tensor(agent.obs_normalizer.normalize(obs), dtype=torch.float32)
    cfg = agent.config.critic
    frozen = copy.deepcopy(agent.actor)

    def objective(actor: torch.nn.Module, next_actor: torch.nn.Module) -> float:
        with torch.no_grad():
            act = torch.tanh(actor(obs_n)[0]).double().numpy()
        nxt, rew = _env_steps(obs, act)
        nxt_n = torch.as_tensor(agent.obs_normalizer.normalize(nxt), dtype=torch.float32)
        with torch.no_grad():
            a2 = torch.tanh(next_actor(nxt_n)[0])
            q1, q2 = agent.q_values_torch(nxt_n, a2, cfg.actor_weights)
        return -float(np.mean(cfg.reward_scale * np.array(rew) + cfg.gamma * torch.minimum(q1, q2).double().numpy()))

    q1, q2, _ = agent._actor_q(obs_n, torch.tanh(agent.actor(obs_n)[0]))
    agent.actor.zero_grad()
    (-torch.minimum(q1, q2).mean()).backward()
    bias = agent.actor.head.bias
    assert bias.grad is not None
    grad = bias.grad[: agent.act_dim].double().numpy().copy()
    h = 1e-3
    ref = {}
    for mode in ("fixed", "policy"):
        fd = []
        for j in range(agent.act_dim):
            vals = []
            for sign in (1.0, -1.0):
                pert = copy.deepcopy(agent.actor)
                with torch.no_grad():
                    pert.head.bias[j] += sign * h
                vals.append(objective(pert, frozen if mode == "fixed" else pert))
            fd.append((vals[0] - vals[1]) / (2 * h))
        ref[mode] = np.array(fd)
    other = "policy" if next_action == "fixed" else "fixed"
    np.testing.assert_allclose(grad, ref[next_action], rtol=2e-2, atol=2e-4)
    assert np.max(np.abs(ref[next_action] - ref[other])) > 10 * np.max(np.abs(grad - ref[next_action]))


@pytest.mark.parametrize("spec,match", [("no_colon", "actor.lookahead"), ("point_env:missing", "actor.lookahead")])
def test_bad_lookahead_names_the_field(spec: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _agent(actor={"lookahead": spec})
    with pytest.raises(ValueError, match="actor.lookahead_next"):
        _agent(actor={"lookahead": "point_env:lookahead_model", "lookahead_next": "sometimes"})


def test_bad_q_action_names_the_field() -> None:
    with pytest.raises(ValueError, match="actor.q_action"):
        _agent(actor={"q_action": "mode"})


def test_n_step_covering_the_episode_fits_the_monte_carlo_return() -> None:
    """critic.n_step >= the episode length: every row ends in the episode's termination, so
    nothing is bootstrapped and Q at the stored pairs is the scaled discounted return to go
    (closed form), whatever the actor; with one-step rows (the paper) it is not."""
    rng = np.random.default_rng(5)
    gamma, scale, n_ep, length = 0.7, 0.1, 6, 4
    episodes = []
    for _ in range(n_ep):
        obs = rng.uniform(-1, 1, size=(length + 1, 4))
        episodes.append((obs, rng.uniform(-1, 1, size=(length, 2)), rng.normal(size=length)))
    crit = {"gamma": gamma, "reward_scale": scale, "data": "buffer", "ridge": 1e-10, "window": None}
    agents = {n: _agent(critic={**crit, "n_step": n}, kernel={"sigma": 0.5, "mu": 1e-6, "max_size": 200})
              for n in (length, 1)}
    for agent in agents.values():
        for obs, act, rew in episodes:
            for t in range(length):
                agent.buffer.add(obs[t], act[t], rew[t], obs[t + 1], t == length - 1, False)
        agent.build_dictionary()
    ref = np.concatenate([[scale * sum(gamma ** (k - t) * rew[k] for k in range(t, length)) for t in range(length)]
                          for _, _, rew in episodes])
    q = {}
    for n, agent in agents.items():
        assert len(agent.dictionary) == n_ep * length  # every pair is an atom: Q can fit each row
        obs = np.concatenate([o[:length] for o, _, _ in episodes])
        act = np.concatenate([a for _, a, _ in episodes])
        q[n] = agent.dictionary.features(agent._sa(obs, act)) @ agent._solve_critic(0)[0]
    np.testing.assert_allclose(q[length], ref, rtol=1e-4, atol=1e-4)
    assert np.max(np.abs(q[1] - ref)) > 1e-2
