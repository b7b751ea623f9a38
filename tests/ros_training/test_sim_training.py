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
import re
from pathlib import Path

import pytest
import torch
from conftest import ROOT, Procs, read_json, trainer_args, wait_until
from training_configs import TINY, with_trainer

pytestmark = pytest.mark.ros

#: Wide Cartesian workspace: the safety clamp must never alter an action, so that the
#: command equals ``env.step(action)`` of the in-process run.
WIDE = ["-p", "workspace_min:=[-5.0, -5.0, -5.0]", "-p", "workspace_max:=[5.0, 5.0, 5.0]"]


def _diag(mon: Path) -> dict[str, str]:
    try:
        return read_json(mon)["diagnostics"]
    except (OSError, ValueError):
        return {}


def _worker(procs: Procs, w: str, episodes: int, seed: int, actor_seed: int, lockstep: bool = False) -> object:
    from klsac_ros.training.graph import worker_ros_args

    ns = worker_ros_args(w)
    procs.node(f"sim_{w}", "ur5_sim_bridge", "sim_node", "--params-file", str(ROOT / "config" / "sim_node.yaml"),
               "-p", "publish_camera:=false", "-p", "lockstep:=true", "-p", f"seed:={seed}", *ns)
    return procs.node(
        f"policy_{w}", "klsac_ros", "policy_node", "--params-file", str(ROOT / "config" / "policy_node.yaml"),
        "-p", "training:=true", "-p", "mode:=lockstep", "-p", "object_source:=ground_truth", "-p", "use_status:=true",
        "-p", "use_sim_time:=true", "-p", "input_timeout:=5.0", "-p", f"episodes:={episodes}",
        "-p", f"episode_seed:={seed}", "-p", f"seed:={actor_seed}", "-p", f"training_lockstep:={str(lockstep).lower()}",
        *WIDE, *ns)


def _done(policy: object) -> int:
    """Transitions the policy node reports when its training episodes are done."""
    m = re.search(r"training episodes done: (\d+), (\d+) transitions", policy.output)  # type: ignore[attr-defined]
    assert m is not None
    return int(m.group(2))


def test_sim_policy_trainer_short_run(procs: Procs, tmp_path: Path) -> None:
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node",
                         *trainer_args(ckpt, with_trainer(TINY, checkpoint_interval=2.0, max_backlog=None)))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    policy = _worker(procs, "w0", 25, 0, 0)
    policy.wait_for("training episodes done", 400)  # type: ignore[attr-defined]
    sent = _done(policy)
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
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
    trainer.wait_for("lockstep schedule", 90)
    policy = _worker(procs, "w0", episodes, seed, actor_seed, lockstep=True)
    policy.wait_for("training episodes done", 600)  # type: ignore[attr-defined]
    sent = _done(policy)
    assert wait_until(lambda: "transitions" in trainer.output, 5)
    trainer.stop()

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
    pols = {w: _worker(procs, w, 5, 10 * i, i) for i, w in enumerate(("w0", "w1"))}
    sent = {}
    for w, p in pols.items():
        p.wait_for("training episodes done", 600)  # type: ignore[attr-defined]
        sent[w] = _done(p)
    total = sum(sent.values())
    assert wait_until(lambda: _diag(mon).get("transitions") == str(total), 30), _diag(mon)
    d = _diag(mon)
    for w, n in sent.items():
        assert d[f"received_{w}"] == str(n)
    assert d["episodes"] == "10" and d["lost"] == "0"
