"""The full graph: sim bridge + policy_node (training mode) + trainer_node, each its own
process, each worker pair in its own namespace.

* a short asynchronous run: every transition the worker published reaches the trainer,
  the dictionary is built, the critic solution is finite, new policy versions reach the
  acting node, a checkpoint appears;
* lock-step: the run equals the in-process reference bit for bit
  (:func:`klsac_ros.training.reference.train_reference`);
* two workers (``/w0``, ``/w1``) feed one trainer.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from conftest import (
    ROOT,
    Procs,
    read_json,
    run_lockstep_graph,
    sim_worker,
    trainer_args,
    wait_until,
    worker_done,
)
from training_configs import TINY, with_trainer

pytestmark = pytest.mark.ros

def _diag(mon: Path) -> dict[str, str]:
    try:
        return read_json(mon)["diagnostics"]
    except (OSError, ValueError):
        return {}


def test_sim_policy_trainer_short_run(procs: Procs, tmp_path: Path) -> None:
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node",
                         *trainer_args(ckpt, with_trainer(TINY, checkpoint_interval=2.0, max_backlog=None)))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    policy = sim_worker(procs, "w0", 25, 0, 0)
    policy.wait_for("training episodes done", 400)  # type: ignore[attr-defined]
    sent = worker_done(policy)
    assert wait_until(lambda: _diag(mon).get("transitions") == str(sent), 30), _diag(mon)
    d = _diag(mon)
    assert d["received_w0"] == str(sent) and d["lost"] == "0" and d["rejected"] == "0"
    assert d["episodes"] == "25"
    assert int(d["dictionary_size"]) > 0 and d["critic_weights_finite"] == "true"
    assert math.isfinite(float(d["critic_residual"]))
    assert int(d["acting_version_w0"]) > 0  # trained weights reached the acting node
    assert (ckpt / "LATEST").exists()


def test_sim_lockstep_equals_in_process_reference(procs: Procs, tmp_path: Path) -> None:
    episodes, seed, actor_seed = 6, 4, 2
    cfg = with_trainer(TINY, mode="lockstep", seed=3, checkpoint_interval=0.0)
    ckpt, sent, _ = run_lockstep_graph(procs, tmp_path, cfg, episodes, seed, actor_seed, 600)

    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import train_reference
    from klsac_ros.training.resume import load_latest
    from ur5_sim_bridge.envs import UR5GraspEnv

    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    ref = train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, episodes, seed, actor_seed)
    final = load_latest(ckpt)
    assert final is not None and ref.agent is not None
    assert sent == len(ref.transitions) == final.agent.env_steps
    ros_eps = final.state["episodes"]["history"]
    assert [e["episode_return"] for e in ros_eps] == [e.episode_return for e in ref.episodes]
    for (name, p), q in zip(final.agent.actor.state_dict().items(), ref.agent.actor.state_dict().values()):
        assert torch.equal(p, q), name
    # the buffer holds exactly the in-process transitions
    b = final.agent.buffer
    for i, t in enumerate(ref.transitions):
        assert (b.obs[i] == t.obs).all() and (b.action[i] == t.action).all() and b.reward[i] == t.reward


def test_two_sim_workers_feed_one_trainer(procs: Procs, tmp_path: Path) -> None:
    trainer = procs.node("trainer", "klsac_ros", "trainer_node",
                         *trainer_args(None, with_trainer(TINY, max_backlog=None), ("w0", "w1")))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    pols = {w: sim_worker(procs, w, 5, 10 * i, i) for i, w in enumerate(("w0", "w1"))}
    sent = {}
    for w, p in pols.items():
        p.wait_for("training episodes done", 600)  # type: ignore[attr-defined]
        sent[w] = worker_done(p)
    total = sum(sent.values())
    assert wait_until(lambda: _diag(mon).get("transitions") == str(total), 30), _diag(mon)
    d = _diag(mon)
    for w, n in sent.items():
        assert d[f"received_{w}"] == str(n)
    assert d["episodes"] == "10" and d["lost"] == "0"
