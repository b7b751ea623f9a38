"""Pure parts of training over topics, without a running graph: conversions, validation,
sequence and episode bookkeeping, config, checkpoints, the trainer loop, the acting helpers."""

from __future__ import annotations

import array
import json
import math
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from conftest import ROOT
from gymnasium import spaces
from training_configs import TINY

from klsac_ros.training.acting import LockstepGate, PolicyHolder, TransitionAssembler, reset_seed
from klsac_ros.training.config import TrainerConfig, load_training_config, trainer_config_from_dict
from klsac_ros.training.conversions import (
    WEIGHTS_FORMAT,
    ProgressInfo,
    TransitionRecord,
    WeightsInfo,
)
from klsac_ros.training.ingest import (
    EpisodeTracker,
    IngestQueue,
    SequenceTracker,
    TransitionValidator,
)
from klsac_ros.training.loop import LoopCallbacks, TrainerLoop, new_run_state
from klsac_ros.training.qos import worker_topic
from klsac_ros.training.resume import (
    LATEST,
    latest_agent_dir,
    latest_generation,
    load_latest,
    save_generation,
)

OBS, ACT = 15, 6


def rec(seq: int = 0, worker: str = "w0", step: int | None = None, episode: int = 1, done: bool = False,
        success: bool = False, reward: float = 1.0, rng: np.random.Generator | None = None) -> TransitionRecord:
    rng = rng or np.random.default_rng(seq)
    return TransitionRecord(
        worker_id=worker, seq=seq, policy_version=0, episode=episode, step=seq if step is None else step,
        episode_seed=-1, obs=rng.uniform(-1, 1, OBS), action=rng.uniform(-1, 1, ACT), reward=reward,
        next_obs=rng.uniform(-1, 1, OBS), terminated=False, truncated=done, success=success,
    )


def _agent(cfg: dict[str, Any] | None = None, seed: int = 0) -> Any:
    from klsac_core.agent import KLSAC

    klsac_cfg, _ = load_training_config(ROOT / "config" / "trainer.yaml", cfg or TINY)
    box = spaces.Box(-np.ones(OBS, dtype=np.float32), np.ones(OBS, dtype=np.float32))
    return KLSAC(box, spaces.Box(-1.0, 1.0, (ACT,), dtype=np.float32), klsac_cfg, seed=seed)


# ------------------------------------------------------------------------------ conversions
def test_transition_message_round_trip(workspace: Path) -> None:
    from klsac_interfaces.msg import Transition
    from klsac_ros.training.conversions import record_from_msg, transition_msg

    r = replace(rec(7, step=3, episode=2, done=True, success=True), policy_version=4, episode_seed=42)
    msg = transition_msg(Transition, r)
    assert isinstance(msg.observation, array.array)
    back = record_from_msg(msg)
    for f in ("worker_id", "seq", "policy_version", "episode", "step", "episode_seed", "reward",
              "terminated", "truncated", "success"):
        assert getattr(back, f) == getattr(r, f), f
    for f in ("obs", "action", "next_obs"):
        assert np.array_equal(getattr(back, f), getattr(r, f))  # bit-exact float64


@pytest.mark.parametrize("frame", ["", "b", "base_link", "abcdefg"])
@pytest.mark.parametrize("worker", ["w", "w0", "worker_12345"])
@pytest.mark.parametrize(("n_obs", "n_act"), [(15, 6), (21, 6), (0, 0), (1, 3)])
def test_cdr_parser_matches_rclpy_serialization(workspace: Path, frame: str, worker: str, n_obs: int,
                                                n_act: int) -> None:
    from rclpy.serialization import serialize_message

    from klsac_interfaces.msg import Transition
    from klsac_ros.training.conversions import record_from_cdr, transition_msg

    rng = np.random.default_rng(n_obs + len(worker) + len(frame))
    r = TransitionRecord(worker, 2**40 + 3, 7, 9, 19, -5, rng.normal(size=n_obs), rng.uniform(-1, 1, n_act),
                         float(rng.normal()), rng.normal(size=n_obs), True, False, True)
    msg = transition_msg(Transition, r)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    back = record_from_cdr(serialize_message(msg))
    assert back.stamp_ns == 12_000_000_345
    for f in ("worker_id", "seq", "policy_version", "episode", "step", "episode_seed", "reward",
              "terminated", "truncated", "success"):
        assert getattr(back, f) == getattr(r, f), f
    for f in ("obs", "action", "next_obs"):
        assert np.array_equal(getattr(back, f), getattr(r, f))


def test_cdr_parser_rejects_damaged_bytes(workspace: Path) -> None:
    from rclpy.serialization import serialize_message

    from klsac_interfaces.msg import Transition
    from klsac_ros.training.conversions import CdrError, record_from_cdr, transition_msg

    data = serialize_message(transition_msg(Transition, rec()))
    for cut in (0, 3, 10, 40, len(data) // 2, len(data) - 3):
        with pytest.raises(CdrError):
            record_from_cdr(data[:cut])
    with pytest.raises(CdrError):
        record_from_cdr(b"\x01\x00" + data[2:])  # big-endian marker
    bad = bytearray(data)
    bad[28:32] = (10**6).to_bytes(4, "little")  # absurd length inside the body
    with pytest.raises(CdrError):
        record_from_cdr(bytes(bad))


def test_weights_progress_and_diagnostics_messages(workspace: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from klsac_interfaces.msg import PolicyWeights, TrainerProgress
    from klsac_ros.training.conversions import (
        diagnostics_msg,
        progress_from_msg,
        progress_msg,
        weights_from_msg,
        weights_msg,
    )

    blob = bytes(range(256)) * 100
    w = WeightsInfo("run", 3, WEIGHTS_FORMAT, blob, 100, 50, 3)
    assert weights_from_msg(weights_msg(PolicyWeights, w)) == w
    p = ProgressInfo("run", "training", 10, 3, 5, 3, {"w0": 7, "w1": 3})
    assert progress_from_msg(progress_msg(TrainerProgress, p)) == p
    d = diagnostics_msg(DiagnosticArray, DiagnosticStatus, KeyValue, "t: training", "hw",
                        {"a": 1, "b": 0.5, "c": True, "d": math.nan}, 1, "msg")
    st = d.status[0]
    assert st.level == DiagnosticStatus.WARN
    assert {kv.key: kv.value for kv in st.values} == {"a": "1", "b": "0.5", "c": "true", "d": "nan"}


def test_worker_topic() -> None:
    assert worker_topic("w0") == "/w0/klsac/transitions"
    assert worker_topic("/w1/") == "/w1/klsac/transitions"


# ------------------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"obs": np.zeros(14)}, "obs_size"),
        ({"action": np.zeros(7)}, "action_size"),
        ({"next_obs": np.zeros(16)}, "next_obs_size"),
        ({"obs": np.full(OBS, math.nan)}, "non_finite"),
        ({"next_obs": np.full(OBS, math.inf)}, "non_finite"),
        ({"action": np.full(ACT, math.nan)}, "non_finite"),
        ({"reward": math.nan}, "non_finite"),
        ({"reward": -math.inf}, "non_finite"),
        ({"action": np.full(ACT, 1.01)}, "action_range"),
        ({"worker_id": "w7"}, "unknown_worker"),
        ({}, None),
        ({"action": np.full(ACT, 1.0)}, None),
    ],
)
def test_validator(change: dict[str, Any], reason: str | None) -> None:
    v = TransitionValidator(OBS, ACT, frozenset({"w0", "w1"}))
    assert v.check(replace(rec(), **change)) == reason


def test_validator_checks_declared_ranges_with_margin() -> None:
    """Issue 16 #4: finite but absurd observations and rewards are rejected against the
    declared bounds plus 10 % of their width; infinite bounds are not checked."""
    low, high = np.zeros(OBS), np.ones(OBS)
    high[0] = math.inf
    v = TransitionValidator(OBS, ACT, obs_low=low, obs_high=high, reward_low=-10.0, reward_high=90.0)
    base = rec()
    inside = replace(base, obs=np.full(OBS, 0.5), next_obs=np.full(OBS, 1.09), reward=-19.0)
    assert v.check(inside) is None
    for obs in (np.r_[1e300, np.full(OBS - 1, 0.5)], np.full(OBS, 0.5)):
        assert v.check(replace(inside, obs=obs)) is None  # obs[0] has no finite bound
    assert v.check(replace(inside, obs=np.r_[0.5, 1.11, np.full(OBS - 2, 0.5)])) == "obs_range"
    assert v.check(replace(inside, next_obs=np.r_[0.5, -0.11, np.full(OBS - 2, 0.5)])) == "obs_range"
    assert v.check(replace(inside, reward=100.0)) is None and v.check(replace(inside, reward=100.1)) == "reward_range"
    assert v.check(replace(inside, reward=-1e300)) == "reward_range"
    with pytest.raises(ValueError, match="obs_low / obs_high"):
        TransitionValidator(OBS, ACT, obs_low=low)


def test_reward_bounds_contain_every_reward_the_task_pays() -> None:
    from ur5_sim_bridge.envs import EnvConfig
    from ur5_sim_bridge.envs.task import reward_bounds, reward_from_distances

    cfg = EnvConfig()
    lo, hi = reward_bounds(cfg)
    rng = np.random.default_rng(0)
    values = [reward_from_distances(float(a), float(b), bool(c), cfg)
              for a, b, c in zip(rng.uniform(0, 2, 2000), rng.uniform(0, 2, 2000), rng.integers(0, 2, 2000))]
    values += [reward_from_distances(0.0, 0.0, False, cfg), reward_from_distances(1e9, 1e9, True, cfg)]
    assert lo <= min(values) and max(values) <= hi
    assert max(values) == pytest.approx(hi) and min(values) == pytest.approx(lo, abs=(cfg.e1 + cfg.e2) * 1e-8)


def test_validator_checks_the_topic_worker() -> None:
    v = TransitionValidator(OBS, ACT, frozenset({"w0", "w1"}))
    assert v.check(rec(worker="w1"), topic_worker="w0") == "unknown_worker"
    assert v.check(rec(worker="w1"), topic_worker="w1") is None


def test_sequence_tracker_counts_gaps_duplicates_and_restarts() -> None:
    t = SequenceTracker()
    assert t.accept("w0", 0).accepted and t.accept("w0", 1).accepted
    v = t.accept("w0", 5)
    assert v.accepted and v.lost == 3
    assert not t.accept("w0", 4).accepted  # duplicate / out of order
    assert not t.accept("w0", 5).accepted
    r = t.accept("w0", 0)
    assert r.accepted and r.restarted  # the worker process restarted
    assert t.lost() == {"w0": 3} and t.received() == {"w0": 4}
    resumed = SequenceTracker({"w0": 100})
    v = resumed.accept("w0", 130)
    assert v.accepted and v.lost == 30  # lost since the checkpoint


def test_sequence_tracker_sessions_tell_a_restart_from_a_replay() -> None:
    """Issue 16 #5: a replayed seq 0 of the same worker session is a duplicate; seq 0 of a
    new session is a restart (nothing counted lost); the sessions survive a checkpoint."""
    t = SequenceTracker()
    for i in range(10):
        assert t.accept("w0", i, session=7).accepted
    for _ in range(3):
        assert not t.accept("w0", 0, session=7).accepted  # replay
    assert t.lost() == {"w0": 0} and t.received() == {"w0": 10}
    v = t.accept("w0", 0, session=9)  # the worker process restarted
    assert v.accepted and v.restarted and v.lost == 0
    assert not t.accept("w0", 0, session=9).accepted
    v = t.accept("w1", 0, session=5)
    assert v.accepted and not v.restarted
    resumed = SequenceTracker(t.next_seq(), t.sessions())
    assert not resumed.accept("w0", 0, session=9).accepted  # still a replay after a resume
    v = resumed.accept("w0", 1, session=3)  # restarted while the trainer was down, continuing the count
    assert v.accepted and v.restarted and v.lost == 0
    legacy = SequenceTracker()  # session 0: unknown (old bags): seq 0 stays a restart
    legacy.accept("w0", 0)
    legacy.accept("w0", 1)
    assert legacy.accept("w0", 0).restarted


def test_transition_session_round_trips_through_cdr(workspace: Path) -> None:
    from rclpy.serialization import serialize_message

    from klsac_interfaces.msg import Transition
    from klsac_ros.training.conversions import record_from_cdr, record_from_msg, transition_msg

    for session in (0, 1, 2**63 - 1, 2**64 - 1):
        r = replace(rec(3), session=session)
        msg = transition_msg(Transition, r)
        assert record_from_msg(msg).session == session
        assert record_from_cdr(serialize_message(msg)).session == session


def test_episode_tracker() -> None:
    t = EpisodeTracker(window=2)
    for i in range(3):
        assert t.add(rec(i, step=i, success=i == 1, reward=2.0)) is None
    res = t.add(rec(3, step=3, done=True, reward=2.0))
    assert res is not None and res.episode_return == 8.0 and res.length == 4
    assert res.success and not res.final_success and res.complete
    # an episode joined in the middle (e.g. after a resume) is marked incomplete
    res2 = t.add(rec(10, step=5, episode=2, done=True))
    assert res2 is not None and not res2.complete
    s = t.summary()
    assert s["success_rate"] == 0.5 and s["return_mean"] == pytest.approx(4.5)
    back = EpisodeTracker.from_state(json.loads(json.dumps(t.state())), window=2)
    assert back.history == t.history and back.episodes == 2


def test_ingest_queue_is_fifo_and_thread_safe() -> None:
    q = IngestQueue()
    n = 5000

    def producer(w: str) -> None:
        for i in range(n):
            q.put(rec(i, worker=w, rng=np.random.default_rng(0)))

    threads = [threading.Thread(target=producer, args=(w,)) for w in ("w0", "w1")]
    for th in threads:
        th.start()
    got: list[TransitionRecord] = []
    while len(got) < 2 * n:
        q.wait(0.01)
        got += q.drain(700)
    for th in threads:
        th.join()
    for w in ("w0", "w1"):
        assert [r.seq for r in got if r.worker_id == w] == list(range(n))
    assert q.put_count == 2 * n and len(q) == 0


# ------------------------------------------------------------------------------ config
def test_trainer_yaml_loads_into_the_core_dataclasses() -> None:
    from klsac_core.config import KLSACConfig, load_config

    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml")
    assert isinstance(klsac_cfg, KLSACConfig)
    assert trainer_cfg == TrainerConfig()  # the file documents the defaults
    k2, t2 = load_training_config(ROOT / "config" / "trainer.yaml", {"trainer": {"mode": "lockstep"},
                                                                     "klsac": {"agent": {"warmup_steps": 5}}})
    assert t2.mode == "lockstep" and k2.agent.warmup_steps == 5 and k2.critic == klsac_cfg.critic
    # training over topics runs the same recipe as in-process training (config/klsac.yaml)
    assert klsac_cfg == load_config(ROOT / "config" / "klsac.yaml")


def test_klsac_file_reference_and_overrides(tmp_path: Path) -> None:
    """klsac_file is read relative to the training file; klsac: overrides it field by field;
    a missing file or an unknown top-level key is an error naming it."""
    from klsac_core.config import config_to_dict, load_config

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.yaml").write_text(yaml.safe_dump({"klsac": {"critic": {"gamma": 0.5, "ridge": 0.01}}}))
    (tmp_path / "t.yaml").write_text(yaml.safe_dump({"klsac_file": "sub/base.yaml", "klsac": {"critic": {"ridge": 0.1}}}))
    k, _ = load_training_config(tmp_path / "t.yaml")
    want = config_to_dict(load_config(tmp_path / "sub" / "base.yaml"))
    want["critic"]["ridge"] = 0.1
    assert config_to_dict(k) == want and k.critic.gamma == 0.5
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"klsac_file": "nope.yaml"}))
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_training_config(tmp_path / "bad.yaml")
    (tmp_path / "typo.yaml").write_text(yaml.safe_dump({"klsac_fil": "sub/base.yaml"}))
    with pytest.raises(ValueError, match="klsac_fil"):
        load_training_config(tmp_path / "typo.yaml")


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"mode": "sometimes"}, "trainer.mode"),
        ({"max_backlog": -1}, "trainer.max_backlog"),
        ({"checkpoint_interval": -1.0}, "trainer.checkpoint_interval"),
        ({"drain_batch": 0}, "trainer.drain_batch"),
        ({"typo": 1}, "trainer.typo"),
        ({"mode": "lockstep", "weights_min_interval": 1.0}, "trainer.weights_min_interval"),
    ],
)
def test_trainer_config_errors_name_the_field(data: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        trainer_config_from_dict(data)


# ------------------------------------------------------------------------------ checkpoints
def test_generations_latest_and_pruning(tmp_path: Path) -> None:
    agent = _agent()
    for i in range(5):
        agent.observe(*(lambda r: (r.obs, r.action, r.reward, r.next_obs, False, False))(rec(i)))
        save_generation(tmp_path, agent, {"run_id": "x", "i": i}, keep=2)
    gens = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("gen-"))
    assert gens == ["gen-000004", "gen-000005"]
    assert (tmp_path / LATEST).read_text().strip() == "gen-000005"
    r = load_latest(tmp_path)
    assert r is not None and r.state["i"] == 4 and r.agent.env_steps == 5 and len(r.agent.buffer) == 5
    assert latest_agent_dir(tmp_path) == tmp_path / "gen-000005" / "agent"
    from klsac_core.policy import ActorPolicy

    ActorPolicy.from_checkpoint(latest_agent_dir(tmp_path))  # deployable by policy_node


def test_crash_leftovers_do_not_matter(tmp_path: Path) -> None:
    from klsac_core.errors import CheckpointError

    agent = _agent()
    assert load_latest(tmp_path) is None
    save_generation(tmp_path, agent, {"run_id": "x"})
    # a crash while writing the next generation leaves a partial directory: LATEST ignores it
    (tmp_path / "gen-000002" / "agent").mkdir(parents=True)
    r = load_latest(tmp_path)
    assert r is not None and r.path.name == "gen-000001"
    # the next save replaces the leftover
    save_generation(tmp_path, agent, {"run_id": "x"})
    assert latest_generation(tmp_path) == tmp_path / "gen-000002"
    # a generation damaged after the fact: the older kept one is used, and the skip is reported
    (tmp_path / "gen-000002" / "trainer" / "trainer.json").write_text("{}")
    r = load_latest(tmp_path)
    assert r is not None and r.path.name == "gen-000001" and "gen-000002" in r.skipped[0]
    assert "Unreadable newer generations skipped" in r.summary()
    with pytest.raises(CheckpointError, match="trainer.json"):
        load_latest(tmp_path, fallback=False)
    (tmp_path / LATEST).write_text("gen-000009\n")
    with pytest.raises(CheckpointError, match="LATEST"):
        load_latest(tmp_path, fallback=False)
    assert load_latest(tmp_path) is not None  # falls back to the generations on disk
    (tmp_path / "gen-000001" / "agent" / "agent.json").write_text("{}")
    with pytest.raises(CheckpointError, match="no readable generation"):
        load_latest(tmp_path)  # nothing readable: never silently a fresh run


# ------------------------------------------------------------------------------ loop
class _Sink:
    def __init__(self) -> None:
        self.weights: list[WeightsInfo] = []
        self.progress: list[ProgressInfo] = []
        self.logs: list[tuple[str, str]] = []

    def callbacks(self) -> LoopCallbacks:
        return LoopCallbacks(self.weights.append, self.progress.append, log=lambda lv, t: self.logs.append((lv, t)))


def _stream(n: int, worker: str = "w0", ep_len: int = 20) -> list[TransitionRecord]:
    rng = np.random.default_rng(1)
    return [rec(i, worker=worker, step=i % ep_len, episode=i // ep_len + 1, done=i % ep_len == ep_len - 1,
                reward=float(rng.normal()), rng=rng) for i in range(n)]


def test_loop_runs_algorithm_2_and_publishes_versions() -> None:
    sink = _Sink()
    agent = _agent()
    loop = TrainerLoop(agent, TrainerConfig(max_backlog=None), IngestQueue(), sink.callbacks())
    loop.publish_weights(force=True)
    loop.process(_stream(160))
    assert agent.env_steps == 160 and len(agent.dictionary) > 0
    assert agent.critic_updates == 160 - 100 + 1
    versions = [w.version for w in sink.weights]
    assert versions[0] == 0 and versions == sorted(set(versions)) and versions[-1] == agent.actor_updates > 0
    assert loop.worker_next_seq == {"w0": 160} and loop.episodes.episodes == 8
    snap = loop._snapshot if False else (loop._refresh_snapshot(), loop.snapshot())[1]
    assert snap["phase"] == "training" and snap["dictionary_size"] == len(agent.dictionary)
    assert math.isfinite(snap["critic_residual"]) and snap["critic_weights_finite"]
    assert any("warm-up done" in t for _, t in sink.logs)


@pytest.mark.parametrize("data, interval", [("batch", 1), ("buffer", 5)])
def test_loop_times_critic_solves_apart(data: str, interval: int) -> None:
    """``critic_solves`` counts the critic-only updates that solved Eq. (19): all of them in
    batch mode, every ``buffer_solve_interval``-th in buffer mode (no actor steps here)."""
    cfg = {**TINY, "klsac": {**TINY["klsac"], "kernel": {**TINY["klsac"]["kernel"], "dictionary": "once"},
                             "critic": {**TINY["klsac"]["critic"], "data": data, "buffer_solve_interval": interval},
                             "actor": {**TINY["klsac"]["actor"], "update_delay": 1000}}}
    agent = _agent(cfg)
    loop = TrainerLoop(agent, TrainerConfig(max_backlog=None), IngestQueue(), _Sink().callbacks())
    loop.process(_stream(160))
    loop._refresh_snapshot()
    snap = loop.snapshot()
    assert agent.actor_updates == 0 and agent.critic_updates == 61
    # update 0 is the build (its own timing); updates 1..60 follow
    expected = sum(1 for k in range(1, 61) if k % interval == 0)
    assert snap["critic_solves"] == expected and math.isfinite(snap["critic_solve_ms_p50"])


def test_loop_skips_updates_when_behind_and_respects_the_budget() -> None:
    agent = _agent()
    q = IngestQueue()
    loop = TrainerLoop(agent, TrainerConfig(max_backlog=10, max_transitions=240), q)
    for r in _stream(120):  # one at a time: never behind
        loop.process([r])
    n_upd = agent.critic_updates
    assert n_upd == 21
    more = _stream(200)[120:]
    loop.process(more)  # 80 at once: the first 69 see a backlog > 10
    assert loop.updates_skipped == 69 and agent.critic_updates == n_upd + 11
    for r in _stream(260)[200:]:
        loop.process([r])
    assert agent.env_steps == 260 and loop.phase == "done"
    assert agent.critic_updates == n_upd + 11 + 40  # the budget ends updates at 240


def test_loop_thread_drains_and_checkpoints(tmp_path: Path) -> None:
    sink = _Sink()
    agent = _agent()
    q = IngestQueue()
    loop = TrainerLoop(agent, TrainerConfig(checkpoint_interval=0.2, max_backlog=None), q, sink.callbacks(),
                       new_run_state(), tmp_path)
    loop.start()
    for r in _stream(130):
        q.put(r)
    deadline = __import__("time").monotonic() + 60
    while agent.env_steps < 130 and __import__("time").monotonic() < deadline:
        __import__("time").sleep(0.05)
    loop.stop()
    assert not loop.alive and agent.env_steps == 130
    r = load_latest(tmp_path)
    assert r is not None and r.agent.env_steps == 130 and r.state["worker_next_seq"] == {"w0": 130}
    assert r.state["run_id"] == loop.run_id and sink.progress[-1].transitions == 130


def test_loop_survives_a_failing_update() -> None:
    sink = _Sink()
    agent = _agent()
    loop = TrainerLoop(agent, TrainerConfig(max_backlog=None), IngestQueue(), sink.callbacks())
    loop.process(_stream(99))

    def boom(*a: Any, **k: Any) -> Any:
        raise np.linalg.LinAlgError("singular")

    agent.update = boom  # type: ignore[method-assign]
    loop.process(_stream(101)[99:])
    assert loop.update_errors == 2 and any(lv == "error" for lv, _ in sink.logs)


# ------------------------------------------------------------------------------ acting
def _weights(agent: Any, run_id: str = "r") -> WeightsInfo:
    return WeightsInfo(run_id, agent.actor_updates, WEIGHTS_FORMAT, agent.policy().state_bytes(),
                       agent.env_steps, agent.critic_updates, agent.actor_updates)


def test_policy_holder_swaps_between_steps_and_keeps_the_sampler_stream() -> None:
    agent = _agent()
    h = PolicyHolder(seed=3)
    h.offer(_weights(agent))
    assert h.policy is None and h.pending_version == 0  # not before swap()
    assert h.swap() and h.version == 0 and not h.swap()
    obs = np.zeros(OBS)
    a1 = h.predict(obs)
    # same weights offered again: the in-place swap keeps the generator running
    h.offer(_weights(agent))
    h.swap()
    a2 = h.predict(obs)
    fresh = PolicyHolder(seed=3)
    fresh.offer(_weights(agent))
    fresh.swap()
    b1, b2 = fresh.predict(obs), fresh.predict(obs)
    assert np.array_equal(a1, b1) and np.array_equal(a2, b2) and not np.array_equal(a1, a2)
    # new weights change the deterministic action
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.add_(0.1)
    agent.actor_updates = 7
    h.offer(_weights(agent))
    h.swap()
    assert h.version == 7 and not np.array_equal(h.predict(obs, True), fresh.predict(obs, True))
    with pytest.raises(ValueError):
        h.offer(replace(_weights(agent), format="other"))
    with pytest.raises(ValueError):
        h.offer(replace(_weights(agent), data=b"garbage"))
    assert h.version == 7 and h.rejected == 2


def test_transition_assembler_and_gate() -> None:
    asm = TransitionAssembler("w3")
    with pytest.raises(RuntimeError):
        asm.outcome(np.zeros(OBS), 0.0, False, False, False)
    asm.decide(np.ones(OBS), np.zeros(ACT), 2, 1, 0, 42)
    r = asm.outcome(np.full(OBS, 2.0), 5.0, False, True, True, 123)
    assert (r.worker_id, r.seq, r.policy_version, r.step, r.episode_seed, r.reward) == ("w3", 0, 2, 0, 42, 5.0)
    assert r.done and asm.next_seq == 1 and not asm.pending
    assert [reset_seed(i, 9) for i in range(3)] == [9, -1, -1]

    agent = _agent()
    h = PolicyHolder()
    g = LockstepGate("w3")
    assert not g.ready(0, h)
    h.offer(_weights(agent))
    h.swap()
    assert g.ready(0, h) and not g.ready(1, h)
    g.update(ProgressInfo("r", "warmup", 1, 0, 0, 0, {"w3": 1}))
    assert g.ready(1, h)
    g.update(ProgressInfo("r", "training", 2, 4, 2, 4, {"w3": 2}))
    assert not g.ready(2, h)  # version 4 not in use yet


def test_final_distances_use_the_task_layout() -> None:
    from klsac_ros.training.task_metrics import final_distances
    from ur5_sim_bridge.envs import EnvConfig
    from ur5_sim_bridge.envs.task import build_observation, distances

    q, g, b, y = np.zeros(6), np.array([0.4, 0.1, 0.3]), np.array([0.5, 0.0, 0.02]), np.array([0.4, 0.2, 0.02])
    obs = build_observation(q, g, b, y).astype(np.float64)
    m = final_distances(replace(rec(), next_obs=obs))
    d_bg, d_by = distances(obs[9:12], obs[6:9], obs[12:15])
    assert m == {"dist_object_gripper": d_bg, "dist_object_target": d_by}
    assert m["dist_object_gripper"] == pytest.approx(np.linalg.norm(b - g), abs=1e-6)
    assert m["dist_object_target"] == pytest.approx(np.linalg.norm(b - y), abs=1e-6)
    assert EnvConfig().max_episode_steps == 20


#: The names a real cell's drivers use (ur_robot_driver, realsense-ros with camera_name
#: "camera"), written here from their documentation, and this suite's own task topics.
DRIVER_NAMES = {
    "/joint_states", "/tcp_pose_broadcaster/pose", "/speed_scaling_state_broadcaster/speed_scaling",
    "/io_and_status_controller/robot_program_running", "/io_and_status_controller/set_io",
    "/io_and_status_controller/io_states", "/forward_position_controller/commands",
    "/scaled_joint_trajectory_controller/joint_trajectory", "/camera/camera/color/image_raw",
    "/camera/camera/color/camera_info", "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/camera/aligned_depth_to_color/camera_info", "/robot_description", "/tf", "/tf_static",
}


def test_relative_names_resolve_to_the_drivers_at_the_root_and_move_with_a_namespace(workspace: Path) -> None:
    """Issue 14 #4: topic/service names are relative; at the root namespace they are the UR
    driver's and realsense-ros' names, under __ns:=/w1 all of them are /w1/... (rclpy's own
    name expansion is the reference); only the shared training topics are absolute, and a
    worker remaps only /clock (the time source's absolute name)."""
    from rclpy.expand_topic_name import expand_topic_name

    from klsac_ros.gripper_node import GRIPPER_PARAMETERS
    from klsac_ros.params import POLICY_PARAMETERS
    from klsac_ros.training.graph import worker_ros_args
    from klsac_ros.training.qos import DIAGNOSTICS_TOPIC, PROGRESS_TOPIC, WEIGHTS_TOPIC
    from klsac_ros.training.worker import TRAINING_PARAMETERS
    from perception.params import PARAMETERS as LOCALIZER_PARAMETERS
    from ur5_sim_bridge.sim_node import TOPICS

    names = set(TOPICS.values()) | {
        str(p.default) for p in (*POLICY_PARAMETERS, *TRAINING_PARAMETERS, *GRIPPER_PARAMETERS, *LOCALIZER_PARAMETERS)
        if p.name.endswith(("_topic", "_service"))}
    assert all(not n.startswith("/") for n in names), sorted(n for n in names if n.startswith("/"))
    at_root = {expand_topic_name(n, "policy_node", "/") for n in names}
    assert DRIVER_NAMES <= at_root and "/clock" in at_root and "/klsac/sim/reset" in at_root
    assert all(expand_topic_name(n, "policy_node", "/w1") == "/w1" + r for n, r in
               zip(sorted(names), sorted(expand_topic_name(n, "policy_node", "/") for n in names)))
    for shared in (WEIGHTS_TOPIC, PROGRESS_TOPIC, DIAGNOSTICS_TOPIC):
        assert shared.startswith("/") and shared not in at_root
    assert worker_ros_args("w1") == ["-r", "__ns:=/w1", "-r", "/clock:=/w1/clock"]


def test_uniform_warmup_is_acted_by_the_holder_and_ends_with_the_warmup() -> None:
    cfg = {"klsac": {**TINY["klsac"], "agent": {"warmup_steps": 30, "warmup_policy": "uniform"}}}
    sink = _Sink()
    agent = _agent(cfg)
    loop = TrainerLoop(agent, TrainerConfig(max_backlog=None), IngestQueue(), sink.callbacks())
    loop.publish_weights(force=True)
    assert sink.weights[-1].explore_uniform and loop.progress_info().explore_uniform
    h = PolicyHolder(seed=1)
    h.offer(sink.weights[-1])
    h.swap()
    a = h.predict(np.zeros(OBS))
    assert a.shape == (ACT,) and np.array_equal(a, np.random.default_rng(1).uniform(-1, 1, ACT))
    loop.process(_stream(30))  # warm-up ends: same version, flag off -> published again
    assert agent.warmed_up and not sink.weights[-1].explore_uniform
    assert sink.weights[-1].version == 0 or sink.weights[-2].explore_uniform is False


def test_reference_runs_are_deterministic() -> None:
    from klsac_ros.training.reference import train_reference
    from ur5_sim_bridge.envs import UR5GraspEnv

    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", TINY)
    klsac_cfg = replace(klsac_cfg, agent=replace(klsac_cfg.agent, warmup_steps=40))
    runs = [train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, 3, 5, 6) for _ in range(2)]
    assert [e.episode_return for e in runs[0].episodes] == [e.episode_return for e in runs[1].episodes]
    assert runs[0].agent is not None and runs[0].agent.critic_updates > 0


def test_training_profiles_of_nodes_yaml(workspace: Path) -> None:
    from klsac_ros.nodes_config import load_profile
    from klsac_ros.params import POLICY_PARAMETERS
    from klsac_ros.trainer_node import TRAINER_PARAMETERS
    from klsac_ros.training.graph import worker_remappings
    from klsac_ros.training.worker import TRAINING_PARAMETERS
    from ur5_sim_bridge.sim_node import SIM_PARAMETERS

    tables = {
        "policy_node": {s.name for s in (*POLICY_PARAMETERS, *TRAINING_PARAMETERS)},
        "sim_node": {s.name for s in SIM_PARAMETERS},
        "trainer_node": {s.name for s in TRAINER_PARAMETERS},
    }
    for profile, workers in (("train", ["w0"]), ("train_2workers", ["w0", "w1"])):
        prof = load_profile(ROOT / "src" / "klsac_ros" / "config" / "nodes.yaml", profile)
        by_key = {n.key: n for n in prof.nodes}
        assert list(by_key["trainer_node"].parameters["workers"]) == workers
        for spec in prof.nodes:
            assert set(spec.parameters) <= tables[spec.executable] | {"use_sim_time"}, spec.key
        for w in workers:
            for key in (f"sim_{w}", f"policy_{w}"):
                assert dict(by_key[key].remappings) == {"__ns": f"/{w}", **worker_remappings(w)}, key
            assert by_key[f"policy_{w}"].parameters["training"] is True


def _lockstep_episodes(seed: int, episodes: int, length: int, first_seed: int, refuse_p: float) -> tuple[list, list]:
    """A model of the lock-step simulator (``sim_node``: one step per command for the
    current state, stale commands dropped, ``reset(seed)`` seeds the layout stream and
    ``reset(-1)`` moves it on, a refused reset changes nothing, the current state re-sent
    when idle) and of delivery (per topic in order, topics interleaved at random, so a
    re-sent state may arrive after the reset's response), driving an
    :class:`EpisodeSequencer`. Returns the seeds of the resets the simulator performed and
    the ``(layout, step)`` of every command it stepped."""
    from collections import deque

    from klsac_ros.training.acting import EpisodeSequencer

    rng = np.random.default_rng(seed)
    sim_ep, sim_step, stream = 0, 0, ("boot", 0)
    layout = {0: stream}
    states: deque = deque([(0, 0, False)])
    requests: deque = deque()
    responses: deque = deque()
    performed: list[int] = []
    stepped: list[tuple] = []
    seq = EpisodeSequencer(first_seed, episodes)
    answered = None
    for _ in range(50_000):
        if seq.finished:
            break
        moves = [m for m, queue in (("deliver", states), ("serve", requests), ("respond", responses)) if queue]
        move = "resend" if not moves or rng.random() < 0.15 else moves[rng.integers(len(moves))]
        if move == "deliver":
            ep, step, ended = states.popleft()
            if (ep, step) == answered:
                continue  # policy_node drops a re-send of the state it answered
            v = seq.on_state(ep, step, ended)
            if v.action == "act":
                requests.append(("step", ep, step))
                answered = (ep, step)
            elif v.action == "reset":
                requests.append(("reset", v.seed))
        elif move == "serve":
            kind, *args = requests.popleft()
            if kind == "step" and tuple(args) == (sim_ep, sim_step) and sim_step < length:
                stepped.append((layout[sim_ep], sim_step))
                sim_step += 1
                states.append((sim_ep, sim_step, sim_step == length))
            elif kind == "reset":
                if rng.random() < refuse_p:
                    responses.append(False)
                    continue
                s = int(args[0])
                stream = (s, 0) if s >= 0 else (stream[0], stream[1] + 1)
                performed.append(s)
                sim_ep, sim_step = sim_ep + 1, 0
                layout[sim_ep] = stream
                states.append((sim_ep, 0, False))
                responses.append(True)
        elif move == "respond":
            seq.reset_done(responses.popleft())
        else:
            states.append((sim_ep, sim_step, sim_step == length))
    assert seq.finished, "the worker never finished its episodes"
    return performed, stepped


@pytest.mark.parametrize("refuse_p", [0.0, 0.3])
def test_episode_sequencer_resets_once_per_episode_whatever_the_resends(refuse_p: float) -> None:
    """The in-process loop (klsac_core.training.train) does reset(first_seed), then
    reset(-1) once per episode, and steps each episode from 0 to its end. Over topics the
    same must happen whatever re-sent copies of old states arrive around a reset (the CI
    failure of the lock-step learning test: a re-sent terminal state seen after the reset's
    response asked for a second reset, moving the layout stream on)."""
    episodes, length, first = 6, 4, 11
    expected_stepped = [((first, e), s) for e in range(episodes) for s in range(length)]
    for seed in range(200):
        performed, stepped = _lockstep_episodes(seed, episodes, length, first, refuse_p)
        assert performed == [first] + [-1] * (episodes - 1), seed
        assert stepped == expected_stepped, seed
