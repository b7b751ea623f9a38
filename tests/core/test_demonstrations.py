"""Demonstrations in KLSAC: DART collection, the behaviour-cloning term, pre-training,
checkpoints, configuration errors. References are independent of the code under test: a
closed-form straight-line controller, hand-computed losses, exact equalities."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from point_env import LineController, PointReachEnv

from klsac_core.agent import KLSAC
from klsac_core.config import config_from_dict
from klsac_core.training import demonstrate, train

BASE = {
    "kernel": {"sigma": 1.0, "mu": 0.1, "max_size": 200, "grow_interval": 40},
    "critic": {"batch_size": 64, "gamma": 0.9},
    "actor": {"hidden_sizes": [64, 64], "batch_size": 128, "update_delay": 2},
    "buffer": {"capacity": 20000},
    "agent": {"warmup_steps": 60},
}


def _agent(seed: int = 0, **over: dict) -> KLSAC:
    cfg = {k: dict(v) for k, v in BASE.items()}
    for k, v in over.items():
        cfg[k].update(v)
    env = PointReachEnv()
    return KLSAC(env.observation_space, env.action_space, config_from_dict(cfg), seed=seed)


@pytest.mark.parametrize("section,key,value,match", [
    ("actor", "bc_weight", -1.0, "actor.bc_weight"),
    ("actor", "q_weight", -0.5, "actor.q_weight"),
    ("actor", "novelty_weight", -1.0, "actor.novelty_weight"),
    ("actor", "q_normalize", 1, "actor.q_normalize"),
    ("actor", "bc_pretrain_steps", -1, "actor.bc_pretrain_steps"),
    ("actor", "bc_pretrain_lr", 0.0, "actor.bc_pretrain_lr"),
    ("agent", "demo_episodes", -2, "agent.demo_episodes"),
    ("agent", "demo_noise", -0.1, "agent.demo_noise"),
    ("agent", "demo_noise", float("nan"), "agent.demo_noise"),
])
def test_bad_demo_settings_name_the_field(section: str, key: str, value: Any, match: str) -> None:
    cfg = {k: dict(v) for k, v in BASE.items()}
    cfg[section][key] = value
    with pytest.raises(ValueError, match=match):
        config_from_dict(cfg)


def test_actor_needs_some_objective() -> None:
    cfg = {k: dict(v) for k, v in BASE.items()}
    cfg["actor"].update(q_weight=0.0, bc_weight=0.0)
    with pytest.raises(ValueError, match="actor.q_weight"):
        config_from_dict(cfg)


def test_dart_collection_executes_noisy_actions_and_labels_clean_ones() -> None:
    env = PointReachEnv()
    expert = LineController()
    agent = _agent()
    stats = demonstrate(env, agent, expert, episodes=5, noise=0.2, seed=3)
    assert len(stats) == 5 and expert.resets == 5
    assert agent.env_steps == 100 and agent.episodes == 5 and agent.demo_episodes == 5
    assert len(agent.buffer) == 100 and agent.demo_size == 100
    obs, labels = agent._demos()
    idx = agent.buffer.ordered_indices()
    # labels are the closed-form expert's action at the recorded state ...
    np.testing.assert_allclose(labels, np.clip((obs[:, 2:4] - obs[:, 0:2]) / 0.15, -1, 1), atol=1e-12)
    np.testing.assert_array_equal(agent.buffer.obs[idx], obs)
    # ... and the executed actions differ from them by the injected noise (std 0.2 before clipping)
    executed = agent.buffer.action[idx]
    inside = np.abs(labels) < 0.5
    diff = (executed - labels)[inside]
    assert 0.15 < diff.std() < 0.25 and np.all(np.abs(executed) <= 1.0)
    # the next state follows the executed action (env dynamics p' = p + 0.15 a, clipped)
    np.testing.assert_allclose(agent.buffer.next_obs[idx][:, 0:2],
                               np.clip(obs[:, 0:2] + 0.15 * executed, -1, 1), atol=1e-12)


def test_noise_free_demonstrations_store_the_expert_action() -> None:
    agent = _agent()
    demonstrate(PointReachEnv(), agent, LineController(), episodes=2, noise=0.0, seed=0)
    obs, labels = agent._demos()
    np.testing.assert_array_equal(agent.buffer.action[agent.buffer.ordered_indices()], labels)


def test_same_seed_same_demonstrations() -> None:
    a, b = _agent(seed=4), _agent(seed=4)
    for agent in (a, b):
        demonstrate(PointReachEnv(), agent, LineController(), episodes=3, noise=0.3, seed=9)
    np.testing.assert_array_equal(a.buffer.action[:60], b.buffer.action[:60])
    c = _agent(seed=5)
    demonstrate(PointReachEnv(), c, LineController(), episodes=3, noise=0.3, seed=9)
    assert not np.array_equal(a.buffer.action[:60], c.buffer.action[:60])


def test_add_demonstration_rejects_bad_labels() -> None:
    agent = _agent()
    with pytest.raises(ValueError, match="expert_action"):
        agent.add_demonstration(np.zeros(4), np.zeros(2), 0.0, np.zeros(4), False, False,
                                expert_action=np.array([1.5, 0.0]))
    with pytest.raises(ValueError, match="expert_action"):
        agent.add_demonstration(np.zeros(4), np.zeros(2), 0.0, np.zeros(4), False, False,
                                expert_action=np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="obs"):
        agent.add_demonstration(np.zeros(3), np.zeros(2), 0.0, np.zeros(4), False, False)
    assert agent.demo_size == 0 and len(agent.buffer) == 0


def test_pretraining_clones_the_controller_on_held_out_states() -> None:
    agent = _agent(actor={"bc_pretrain_steps": 1500, "bc_pretrain_lr": 1e-3})
    demonstrate(PointReachEnv(), agent, LineController(), episodes=60, noise=0.3, seed=0)
    out = agent.pretrain()
    assert out["bc_steps"] == 1500 and agent.warmed_up and out["atoms_added"] > 0
    rng = np.random.default_rng(123)
    obs = np.concatenate([rng.uniform(-0.8, 0.8, (500, 2)), rng.uniform(-0.8, 0.8, (500, 2))], axis=1)
    expert = np.clip((obs[:, 2:4] - obs[:, 0:2]) / 0.15, -1, 1)
    untrained = _agent().predict(obs)
    err, err0 = np.abs(agent.predict(obs) - expert).mean(), np.abs(untrained - expert).mean()
    assert err < 0.1 < err0, (err, err0)


def test_bc_loss_is_the_mean_squared_error_of_the_deterministic_action() -> None:
    agent = _agent()
    demonstrate(PointReachEnv(), agent, LineController(), episodes=4, noise=0.1, seed=1)
    agent.pretrain()
    state = agent.rng.bit_generator.state
    loss = float(agent._bc_loss().detach())
    agent.rng.bit_generator.state = state
    obs, labels = agent._demos()
    idx = agent.rng.integers(0, obs.shape[0], size=agent.config.actor.batch_size)
    with torch.no_grad():
        mean, _ = agent.actor(torch.as_tensor(agent.obs_normalizer.normalize(obs[idx]), dtype=torch.float32))
    ref = float(np.mean((np.tanh(mean.numpy().astype(np.float64)) - labels[idx]) ** 2))
    assert loss == pytest.approx(ref, rel=1e-5)


def test_bc_only_actor_step_follows_the_demonstrations() -> None:
    """q_weight 0: an actor step is a pure BC step (the critic does not move the actor)."""
    agent = _agent(actor={"q_weight": 0.0, "bc_weight": 1.0, "update_delay": 1, "gradient_steps": 50})
    demonstrate(PointReachEnv(), agent, LineController(), episodes=10, noise=0.2, seed=2)
    agent.pretrain()
    before = float(np.mean([float(agent._bc_loss().detach()) for _ in range(10)]))
    for _ in range(10):
        st = agent.update()
    after = float(np.mean([float(agent._bc_loss().detach()) for _ in range(10)]))
    assert st.actor_updated and np.isfinite(st.bc_loss) and np.isfinite(st.q_entropy_ratio)
    assert after < 0.5 * before


def test_train_collects_configured_demonstrations_first() -> None:
    agent = _agent(agent={"demo_episodes": 4, "demo_noise": 0.1}, actor={"bc_weight": 1.0, "bc_pretrain_steps": 10})
    with pytest.raises(ValueError, match="agent.demo_episodes"):
        train(PointReachEnv(), agent, 1)
    expert = LineController()
    stats = train(PointReachEnv(), agent, 3, demonstrator=expert)
    assert len(stats) == 3 and agent.demo_episodes == 4 and agent.episodes == 7 and agent.env_steps == 140
    assert expert.resets == 4
    train(PointReachEnv(), agent, 1, demonstrator=expert)  # demonstrations are collected once
    assert agent.demo_episodes == 4 and expert.resets == 4


def test_checkpoint_keeps_the_demonstrations(tmp_path: Path) -> None:
    agent = _agent(actor={"bc_weight": 1.0})
    demonstrate(PointReachEnv(), agent, LineController(), episodes=4, noise=0.1, seed=1)
    agent.pretrain()
    agent.update()
    agent.save(tmp_path / "ck")
    back = KLSAC.load(tmp_path / "ck")
    assert back.demo_size == agent.demo_size and back.demo_episodes == 4
    for x, y in zip(agent._demos(), back._demos()):
        np.testing.assert_array_equal(x, y)
    s1, s2 = agent.update(), back.update()
    assert s1.bc_loss == s2.bc_loss and s1.actor_loss == s2.actor_loss


def test_cli_trains_with_demonstrations_and_exports_a_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    import yaml
    from point_env import ENV_ID

    from klsac_core.cli import main
    from klsac_core.policy import ActorPolicy

    cfg = {k: dict(v) for k, v in BASE.items()}
    cfg["agent"].update(demo_episodes=5, demo_noise=0.1)
    cfg["actor"].update(bc_weight=1.0, bc_pretrain_steps=5)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({"klsac": cfg}))
    out = tmp_path / "run"
    args = ["train", "--env", ENV_ID, "--config", str(path), "--episodes", "2", "--out", str(out), "--no-progress"]
    assert main(args) == 2  # no env module offers a demonstrator
    assert "agent.demo_episodes" in capsys.readouterr().err
    assert main([*args, "--demonstrator", "point_env"]) == 2
    assert "MODULE:CALLABLE" in capsys.readouterr().err
    assert main([*args, "--env-module", "point_env"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["demo_episodes"] == 5 and summary["episodes"] == 2 and summary["env_steps"] == 140
    import csv

    with open(out / "updates.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    # one row per update: warm-up 60 transitions = the 100 demonstration steps, then 40 steps
    assert len(rows) == 40 and {"actor_loss", "q_mean", "alpha", "bc_loss", "q_entropy_ratio"} <= set(rows[0])
    assert [int(r["env_steps"]) for r in rows] == list(range(101, 141))
    assert any(r["actor_updated"] == "True" and float(r["bc_loss"]) >= 0 for r in rows)
    # the same scalars as TensorBoard event files, read back by TensorBoard's own reader
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (event_file,) = (out / "tensorboard").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(event_file), size_guidance={"scalars": 0})
    acc.Reload()
    q = acc.Scalars("update/q_mean")
    assert [e.step for e in q] == [int(r["env_steps"]) for r in rows]
    np.testing.assert_allclose([e.value for e in q], [float(r["q_mean"]) for r in rows], rtol=1e-6)
    bc = [(int(r["env_steps"]), float(r["bc_loss"])) for r in rows if r["bc_loss"] not in ("", "nan")]
    assert [(e.step, pytest.approx(e.value, rel=1e-6)) for e in acc.Scalars("update/bc_loss")] == bc
    assert [e.value for e in acc.Scalars("episode/length")] == [20.0, 20.0]
    prov = tmp_path / "prov.json"
    prov.write_text(json.dumps({"seed": 0, "command": "klsac train ..."}))
    model = tmp_path / "model"
    assert main(["export", "--checkpoint", str(out / "checkpoint"), "--out", str(model), "--provenance", str(prov)]) == 0
    assert json.loads((model / "provenance.json").read_text())["seed"] == 0
    obs = np.array([0.1, -0.2, 0.5, 0.4])
    np.testing.assert_array_equal(ActorPolicy.from_checkpoint(model).predict(obs),
                                  ActorPolicy.from_checkpoint(out / "checkpoint").predict(obs))
    assert main(["export", "--checkpoint", str(tmp_path / "nope"), "--out", str(model), "--provenance", str(prov)]) == 2
    assert "not found" in capsys.readouterr().err


def test_critic_window_keeps_demonstrations_and_the_newest_rows() -> None:
    agent = _agent(critic={"window": 30, "data": "buffer"})
    demonstrate(PointReachEnv(), agent, LineController(), episodes=2, noise=0.1, seed=0)  # rows 0..39
    env = PointReachEnv()
    obs, _ = env.reset(seed=1)
    for t in range(100):  # rows 40..139
        agent.buffer.add(obs, np.zeros(2), 0.0, obs, False, t % 20 == 19)
    np.testing.assert_array_equal(agent.critic_rows(), np.r_[0:40, 110:140])
    unbounded = _agent(critic={"data": "buffer"})
    unbounded.buffer = agent.buffer
    np.testing.assert_array_equal(unbounded.critic_rows(), np.arange(140))
    with pytest.raises(ValueError, match="critic.window"):
        config_from_dict({**BASE, "critic": {"window": 0}})


@pytest.mark.parametrize("form", ["fixed_point", "target"])
def test_parallel_twin_solves_equal_the_sequential_ones(form: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """critic.workers only changes speed: the twins solved on two threads (and the phi(c)
    shared between them) give bit-identical weights and actors to solving one after the
    other with the kernel recomputed, over several chunks and with the target form."""
    import klsac_core.agent as agent_mod

    def run(workers: int, cache_bytes: int) -> KLSAC:
        monkeypatch.setattr(agent_mod, "_PHI_CACHE_BYTES", cache_bytes)
        agent = _agent(critic={"data": "buffer", "form": form, "chunk_size": 37, "buffer_solve_interval": 5,
                               "workers": workers},
                       agent={"demo_episodes": 4, "demo_noise": 0.1}, actor={"bc_weight": 1.0, "bc_pretrain_steps": 10})
        train(PointReachEnv(), agent, 8, seed=3, demonstrator=LineController())
        return agent

    ref = run(1, 0)  # sequential, no phi cache: the kernel is evaluated per twin
    for workers, cache in ((1, 1 << 30), (2, 1 << 30)):
        other = run(workers, cache)
        assert other.critic_updates == ref.critic_updates > 20
        for i in range(2):
            np.testing.assert_array_equal(other.w[i], ref.w[i])
            np.testing.assert_array_equal(other.w_bar[i], ref.w_bar[i])
        for p, q in zip(other.actor.parameters(), ref.actor.parameters()):
            assert torch.equal(p, q)
    with pytest.raises(ValueError, match="critic.workers"):
        config_from_dict({**BASE, "critic": {"workers": 0}})


def test_kernel_input_map_is_appended_and_differentiable() -> None:
    """kernel.input_map: the kernel input is concat(norm(s), a, map_scale * f(s, a)) on the
    raw state; the torch path (the actor's gradient) agrees with the numpy path (the solve)
    and its action gradient with central finite differences of the numpy Q."""
    agent = _agent(kernel={"input_map": "point_env:predicted_goal_offset", "map_scale": 5.0},
                   agent={"demo_episodes": 3, "demo_noise": 0.1}, actor={"bc_weight": 1.0, "bc_pretrain_steps": 5})
    train(PointReachEnv(), agent, 3, seed=0, demonstrator=LineController())
    rng = np.random.default_rng(1)
    obs = rng.uniform(-0.9, 0.9, size=(6, 4))
    act = rng.uniform(-1, 1, size=(6, 2))
    c = agent._sa(obs, act)
    want = np.concatenate([agent._norm_obs(obs), act, 5.0 * (obs[:, :2] + 0.15 * act - obs[:, 2:])], axis=1)
    np.testing.assert_allclose(c, want, atol=1e-12)
    assert agent.dictionary.atoms.shape[1] == 8

    s = torch.as_tensor(agent._norm_obs(obs), dtype=torch.float64)
    a = torch.tensor(act, dtype=torch.float64, requires_grad=True)
    w = torch.as_tensor(agent.w[0])
    q = agent.dictionary.features_torch(agent.kernel_input_torch(s, a)) @ w
    np.testing.assert_allclose(q.detach().numpy(), agent.dictionary.features(c) @ agent.w[0], rtol=1e-9, atol=1e-9)
    (grad,) = torch.autograd.grad(q.sum(), a)
    eps = 1e-6
    for j in range(2):
        d = np.zeros(2)
        d[j] = eps
        fd = (agent.dictionary.features(agent._sa(obs, act + d)) - agent.dictionary.features(agent._sa(obs, act - d))) \
            @ agent.w[0] / (2 * eps)
        np.testing.assert_allclose(grad.numpy()[:, j], fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(("value", "match"), [("no_colon", "module:callable"), ("nosuchmodule_xyz:f", "cannot load"),
                                              ("point_env:PointReachEnv.max_steps", "cannot load"),
                                              ("point_env:__doc__", "not callable")])
def test_bad_kernel_input_map_names_the_field(value: str, match: str) -> None:
    with pytest.raises(ValueError, match=f"kernel.input_map.*{match}"):
        _agent(kernel={"input_map": value})
    with pytest.raises(ValueError, match="kernel.map_scale"):
        config_from_dict({**BASE, "kernel": {"map_scale": 0.0}})


def test_self_imitation_stores_exactly_the_successful_training_episodes(tmp_path: Path) -> None:
    """agent.self_imitation: the behaviour-cloning store grows by the (state, executed
    action) pairs of the episodes the env reported successful, read back from the replay
    buffer (an independent record of what was executed), and by nothing else."""
    agent = _agent(seed=2, agent={"self_imitation": True})
    stats = train(PointReachEnv(), agent, episodes=12, seed=5)
    successes = [st.success for st in stats]
    assert any(successes) and not all(successes)  # the reference needs both kinds
    idx = agent.buffer.ordered_indices()
    bounds = np.cumsum([0] + [st.length for st in stats])
    want = [i for k, st in enumerate(stats) if st.success for i in idx[bounds[k]:bounds[k + 1]]]
    assert agent.demo_size == 0 and agent.imitation_size == len(want)
    obs, labels = agent._demos()
    np.testing.assert_array_equal(obs, agent.buffer.obs[want])
    np.testing.assert_array_equal(labels, agent.buffer.action[want])
    # a checkpoint keeps both stores apart (the solve window counts demonstrations only)
    agent.save(tmp_path / "ck")
    back = KLSAC.load(tmp_path / "ck")
    assert back.demo_size == 0 and back.imitation_size == len(want)
    np.testing.assert_array_equal(back._demos()[0], obs)
    # off (the default): the same run stores nothing
    off = _agent(seed=2)
    train(PointReachEnv(), off, episodes=12, seed=5)
    assert off.imitation_size == 0


def test_self_imitation_setting_and_input_are_checked() -> None:
    cfg = {k: dict(v) for k, v in BASE.items()}
    cfg["agent"]["self_imitation"] = "yes"
    with pytest.raises(ValueError, match="agent.self_imitation"):
        config_from_dict(cfg)
    agent = _agent()
    with pytest.raises(ValueError, match="actions"):
        agent.add_imitation(np.zeros((3, agent.obs_dim)), np.full((3, agent.act_dim), 2.0))
    with pytest.raises(ValueError, match="obs"):
        agent.add_imitation(np.zeros((2, agent.obs_dim)), np.zeros((3, agent.act_dim)))


def test_expert_relabel_labels_every_visited_state_with_the_teachers_action() -> None:
    """agent.expert_relabel (DAgger): every state a training episode acted on joins the
    behaviour-cloning store with the teacher's action on it, here the closed-form
    straight-line controller (an independent reference); the teacher is reset at every
    episode and never acts on the env (the same run without it visits the same states)."""
    teacher = LineController()
    agent = _agent(seed=4, agent={"expert_relabel": True})
    stats = train(PointReachEnv(), agent, episodes=6, seed=9, demonstrator=teacher)
    idx = agent.buffer.ordered_indices()
    assert teacher.resets == 6 and agent.demo_size == 0
    assert agent.imitation_size == sum(st.length for st in stats) == len(idx)
    obs, labels = agent._demos()
    np.testing.assert_array_equal(obs, agent.buffer.obs[idx])  # every state, in order
    np.testing.assert_allclose(labels, np.clip((obs[:, 2:4] - obs[:, 0:2]) / 0.15, -1, 1), atol=1e-12)
    # the learner's own actions are not the labels (they are its samples)
    assert not np.allclose(agent.buffer.action[idx], labels)
    # with bc_weight 0 the labels change no update: the run without the teacher is the same
    off = _agent(seed=4)
    train(PointReachEnv(), off, episodes=6, seed=9)
    np.testing.assert_array_equal(off.buffer.obs[off.buffer.ordered_indices()], agent.buffer.obs[idx])
    assert off.imitation_size == 0


def test_expert_relabel_teacher_sees_the_info_its_state_came_with() -> None:
    """A privileged teacher acts on ``info`` (``PrivilegedExpert``: the true state), so it
    must get the info returned with the state: the reset's ({}) for the first, then the
    step's. This teacher answers ``(info["dist_goal"], 0)``, 0 without it; the reference is
    the distance recomputed from each stored state."""

    class InfoTeacher:
        def reset(self) -> None:
            pass

        def act(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> np.ndarray:
            return np.array([(info or {}).get("dist_goal", 0.0), 0.0])

    agent = _agent(seed=1, agent={"expert_relabel": True})
    stats = train(PointReachEnv(), agent, episodes=3, seed=2, demonstrator=InfoTeacher())
    obs, labels = agent._demos()
    want = np.clip(np.linalg.norm(obs[:, 0:2] - obs[:, 2:4], axis=1), -1, 1)
    want[np.cumsum([0] + [st.length for st in stats])[:-1]] = 0.0  # first states: the reset's info
    np.testing.assert_allclose(labels[:, 0], want, atol=1e-12)


def test_expert_relabel_needs_a_teacher_and_a_bool() -> None:
    with pytest.raises(ValueError, match="agent.expert_relabel.*demonstrator"):
        train(PointReachEnv(), _agent(agent={"expert_relabel": True}), episodes=1)
    cfg = {k: dict(v) for k, v in BASE.items()}
    cfg["agent"]["expert_relabel"] = 1
    with pytest.raises(ValueError, match="agent.expert_relabel"):
        config_from_dict(cfg)
