"""Offline dataset, policy regression and offline training from bags (no ROS graph).

Bags are written by ``klsac_ros.bag.rollouts`` (the env stepped as sim_node steps it, in
sim_node's topic layout) or from messages built here.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from klsac_ros.bag.__main__ import main
from klsac_ros.bag.dataset import TransitionDataset, load_bag_dataset
from klsac_ros.bag.errors import MissingTopicError, TaskMismatchError
from klsac_ros.bag.offline import RandomPolicy, evaluate_in_sim, train_offline
from klsac_ros.bag.regress import regress
from klsac_ros.bag.rollouts import EpisodeSpec, source_interface_roots, write_rollout_bag
from klsac_ros.bag.storage import BagWriter
from klsac_ros.bag.typesupport import TypeRegistry

pytest.importorskip("pybullet")
pytest.importorskip("klsac_core.agent")

from klsac_core.config import KLSACConfig  # noqa: E402
from ur5_sim_bridge.envs import task  # noqa: E402
from ur5_sim_bridge.envs.config import EnvConfig  # noqa: E402

CFG = EnvConfig()
#: Offline KLSAC (behaviour-regularised actor) must beat uniform random actions by this
#: factor on the mean episode return (Eq. (26) reward) over the same 20 seeded episodes.
BEAT_RANDOM_FACTOR = 1.5


@pytest.fixture(scope="module")
def rollout_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("roll") / "bag"
    specs = [EpisodeSpec("expert", seed=i) for i in range(3)]
    specs += [EpisodeSpec("noisy", 0.3, seed=50), EpisodeSpec("random", seed=60)]
    return path, write_rollout_bag(path, specs, rng_seed=1)


def _bounds(obstacles: bool = False) -> tuple[np.ndarray, np.ndarray]:
    low, high = task.observation_bounds(CFG, obstacles)
    return np.asarray(low, np.float64), np.asarray(high, np.float64)


def _small_config() -> KLSACConfig:
    from klsac_core.config import with_overrides

    return with_overrides(KLSACConfig(), {"kernel": {"max_size": 200}, "critic": {"batch_size": 64},
                                           "actor": {"batch_size": 64, "hidden_sizes": [32, 32]}})


def test_dataset_rebuilt_from_topics_matches_the_env(rollout_bag: tuple[Path, dict[str, Any]]) -> None:
    path, truth = rollout_bag
    data, report = load_bag_dataset([path])
    assert len(data) == truth["steps"] and data.num_episodes == 5
    assert data.obs_dim == 15 and report.source == "topics"
    assert report.action_sources == {"forward": truth["steps"]}
    # rewards recomputed with task.reward equal what the env paid, step by step
    assert report.reward_max_abs_error < 1e-6
    np.testing.assert_allclose(data.episode_returns(), truth["returns"], rtol=1e-5)
    assert np.all(np.abs(data.actions) <= 1.0)
    assert data.truncated.sum() + data.terminated.sum() == 5  # one end per episode
    # s' of step t is s of step t+1 within an episode
    same = data.episodes[1:] == data.episodes[:-1]
    np.testing.assert_allclose(data.next_observations[:-1][same], data.observations[1:][same])


def test_dataset_npz_round_trip_and_cli(
    rollout_bag: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, truth = rollout_bag
    out = tmp_path / "d.npz"
    assert main(["dataset", str(path), "-o", str(out)]) == 0
    assert f"wrote {truth['steps']} transitions" in capsys.readouterr().out
    data = TransitionDataset.load(out)
    data.validate(15)
    assert len(data) == truth["steps"] and data.meta["bags"] == [str(path)]


def test_wrong_task_is_named(rollout_bag: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    path, _ = rollout_bag
    with pytest.raises(TaskMismatchError, match="plain grasping.*21-D"):
        load_bag_dataset([path], obstacles=True)
    obstacle_bag = tmp_path / "obst"
    write_rollout_bag(obstacle_bag, [EpisodeSpec("expert", seed=3)], obstacles=True)
    data, _ = load_bag_dataset([obstacle_bag])
    assert data.obs_dim == 21
    with pytest.raises(TaskMismatchError, match="cannot mix tasks"):
        load_bag_dataset([path, obstacle_bag])
    assert main(["dataset", str(path), "-o", str(tmp_path / "x.npz"), "--task", "obstacles"]) == 2


def test_missing_topics_are_named(tmp_path: Path) -> None:
    bag = tmp_path / "empty"
    BagWriter(bag).close()
    with pytest.raises(MissingTopicError, match="/joint_states"):
        load_bag_dataset([bag])


def _transition_bag(path: Path, rows: list[dict[str, Any]]) -> None:
    registry = TypeRegistry(extra_roots=source_interface_roots())
    msgtype = "klsac_interfaces/msg/Transition"
    msgdef, type_hash = registry.definition(msgtype)
    store = registry.typestore
    types = store.types
    with BagWriter(path) as writer:
        tid = writer.add_topic("/w0/klsac/transitions", msgtype, msgdef=msgdef, type_hash=type_hash)
        for i, row in enumerate(rows):
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=i, nanosec=0), frame_id="")
            msg = types[msgtype](
                header=header, worker_id="w0", seq=row["seq"], policy_version=0,
                episode=row["episode"], step=row["step"], episode_seed=-1,
                observation=np.asarray(row["obs"], float), action=np.asarray(row["action"], float),
                reward=row["reward"], next_observation=np.asarray(row["next_obs"], float),
                terminated=False, truncated=row["step"] == 1, success=False, session=7)
            writer.write(tid, 1000 + i, bytes(store.serialize_cdr(msg, msgtype)))


def test_recorded_transitions_source(tmp_path: Path) -> None:
    rows = [{"seq": s, "episode": 1 + s // 2, "step": s % 2, "obs": [float(s)] * 15,
             "next_obs": [float(s + 1)] * 15, "action": [0.1] * 6, "reward": float(s)}
            for s in (0, 1, 2, 3, 5)]  # seq 4 lost
    bag = tmp_path / "t"
    _transition_bag(bag, rows)
    data, report = load_bag_dataset([bag])
    assert report.source == "transitions" and len(data) == 5 and report.lost_messages == 1
    assert data.num_episodes == 3
    np.testing.assert_allclose(data.rewards, [0, 1, 2, 3, 5])
    bad = tmp_path / "bad"
    _transition_bag(bad, [dict(rows[0], obs=[0.0] * 21, next_obs=[0.0] * 21)])
    with pytest.raises(TaskMismatchError, match="21-D"):
        load_bag_dataset([bad], obstacles=False)


@pytest.fixture(scope="module")
def checkpoint(rollout_bag: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    path, _ = rollout_bag
    data, _ = load_bag_dataset([path])
    low, high = _bounds()
    agent, result = train_offline(data, _small_config(), obs_low=low, obs_high=high, steps=40,
                                  seed=0, bc_weight=1.0, q_weight=0.1)
    assert result.actor_updates == 40 and result.dictionary_size > 0
    out = tmp_path_factory.mktemp("ckpt") / "agent"
    agent.save(out)
    return out


def _increment_bag(path: Path, observations: np.ndarray, actions: np.ndarray) -> None:
    registry = TypeRegistry(extra_roots=source_interface_roots())
    msgtype = "klsac_interfaces/msg/JointIncrement"
    msgdef, type_hash = registry.definition(msgtype)
    store = registry.typestore
    types = store.types
    with BagWriter(path) as writer:
        tid = writer.add_topic("/klsac/policy/command", msgtype, msgdef=msgdef, type_hash=type_hash)
        for i, (obs, act) in enumerate(zip(observations, actions)):
            msg = types[msgtype](
                header=types["std_msgs/msg/Header"](
                    stamp=types["builtin_interfaces/msg/Time"](sec=i, nanosec=0), frame_id=""),
                name=["j"] * 6, observation=np.asarray(obs, float), action=np.asarray(act, float),
                delta=np.asarray(act, float) * 0.12, position=np.zeros(6), sent=True,
                blocked_reason="", latency_ms=1.0, compute_ms=0.5)
            writer.write(tid, 1000 + i, bytes(store.serialize_cdr(msg, msgtype)))


def test_regression_against_own_and_expert_actions(
    checkpoint: Path, rollout_bag: tuple[Path, dict[str, Any]], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from klsac_core.policy import ActorPolicy

    path, _ = rollout_bag
    policy = ActorPolicy.from_checkpoint(checkpoint)
    data, _ = load_bag_dataset([path])
    own = policy.predict(data.observations[:30])
    _increment_bag(tmp_path / "inc", data.observations[:30], own)
    same = regress(tmp_path / "inc", checkpoint)
    assert same.source == "increments" and same.samples == 30
    assert same.overall["max"] < 1e-5  # the policy's own decisions: identical
    # against the recorded (expert / noisy / random) commands: a real difference, per joint
    report = regress(path, checkpoint, source="topics")
    assert report.samples == len(data) and set(report.per_joint) >= {"elbow_joint"}
    assert report.overall["mae"] > 0.01
    assert report.per_joint["elbow_joint"]["max_rad"] == pytest.approx(
        report.per_joint["elbow_joint"]["max"] * CFG.max_joint_step)
    out = tmp_path / "r.json"
    assert main(["regress", str(tmp_path / "inc"), "--checkpoint", str(checkpoint),
                 "--json", str(out), "--max-mae", "0.001"]) == 0
    assert json.loads(out.read_text())["samples"] == 30
    assert main(["regress", str(path), "--checkpoint", str(checkpoint), "--max-mae", "0.001"]) == 1
    text = capsys.readouterr().out
    assert "shoulder_pan_joint" in text and "FAIL" in text


def test_regression_wrong_task(checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _increment_bag(tmp_path / "inc21", np.zeros((3, 21)), np.zeros((3, 6)))
    with pytest.raises(TaskMismatchError, match="15-D.*21-D"):
        regress(tmp_path / "inc21", checkpoint)
    assert main(["regress", str(tmp_path / "inc21"), "--checkpoint", str(checkpoint)]) == 2
    assert "different task" in capsys.readouterr().err


@pytest.mark.slow
def test_offline_policy_beats_random_in_sim(tmp_path: Path) -> None:
    """Bag of scripted-expert + noisy + random episodes -> offline KLSAC -> simulation."""
    bag = tmp_path / "demo"
    specs = [EpisodeSpec("expert", seed=i) for i in range(20)]
    specs += [EpisodeSpec("noisy", 0.2, seed=100 + i) for i in range(20)]
    specs += [EpisodeSpec("random", seed=200 + i) for i in range(10)]
    write_rollout_bag(bag, specs, rng_seed=0)
    out = tmp_path / "agent"
    # 600 actor steps: trained / random mean return 2.33 here, 1.89-2.38 over bag rng and
    # train seeds 0-4 (1000 steps: 2.41 here, 2.02-2.46), against the 1.5 required
    assert main(["train", "--bag", str(bag), "--out", str(out), "--steps", "600",
                 "--eval-episodes", "20"]) == 0
    summary = json.loads((tmp_path / "agent_offline.json").read_text())
    trained, random = summary["evaluation"]["trained"], summary["evaluation"]["random"]
    assert trained["mean_return"] >= BEAT_RANDOM_FACTOR * random["mean_return"], summary["evaluation"]
    # the same policy through the public loader gives the same numbers
    from klsac_core.policy import ActorPolicy

    again = evaluate_in_sim(ActorPolicy.from_checkpoint(out), CFG, obstacles=False, episodes=20)
    assert again["mean_return"] == pytest.approx(trained["mean_return"])
    base = evaluate_in_sim(RandomPolicy(0), CFG, obstacles=False, episodes=20)
    assert base["mean_return"] == pytest.approx(random["mean_return"])


def test_rollout_cli_writes_demonstrations_the_trainer_loads(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``bag rollout``: scripted-expert episodes with DART noise, in sim_node's layout; the
    dataset the trainer's ``demo_bags`` reads has those episodes, and an agent takes them
    as demonstrations (replay buffer + BC store)."""
    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict
    from klsac_ros.bag.offline import add_dataset_demonstrations
    from ur5_sim_bridge.envs import UR5GraspEnv

    out = tmp_path / "demos"
    assert main(["rollout", "-o", str(out), "--episodes", "3", "--noise", "0.1", "--seed", "7"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 3 and summary["steps"] > 0
    data, _ = load_bag_dataset([out])
    assert data.num_episodes == 3 and len(data) == summary["steps"]
    env = UR5GraspEnv()
    cfg = config_from_dict({"agent": {"warmup_steps": 10, "demo_episodes": 3}, "kernel": {"max_size": 50},
                            "actor": {"hidden_sizes": [16], "bc_weight": 1.0, "bc_pretrain_steps": 3}})
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)
    res = add_dataset_demonstrations(agent, data)
    assert res["episodes"] == 3 and agent.demo_size == len(data) == len(agent.buffer) and agent.warmed_up
    assert res["bc_steps"] == 3
    assert main(["rollout", "-o", str(out), "--episodes", "1"]) == 2  # the bag exists: refused
    assert main(["rollout", "-o", str(tmp_path / "x"), "--episodes", "0"]) == 2
    assert "--episodes" in capsys.readouterr().err
    env.close()


def test_a_state_other_than_the_measured_joints_is_refused_from_topics(
        rollout_bag: tuple[Path, dict[str, Any]]) -> None:
    """/joint_states give the measured-joint state only: an env config with the set-point
    state (or the previous increment) is refused by field name, not rebuilt wrongly."""
    import dataclasses

    path, _ = rollout_bag
    sp = dataclasses.replace(CFG, action_reference="setpoint", observe_setpoint=True)
    with pytest.raises(ValueError, match="observe_setpoint: True"):
        load_bag_dataset([path], env_config=sp)
    with pytest.raises(ValueError, match="observe_last_action: True"):
        load_bag_dataset([path], env_config=dataclasses.replace(CFG, observe_last_action=True))
