"""Training over topics with separate processes: an acting worker (the grasping env and the
acting code of policy_node) and trainer_node. Short budget; checks the plumbing of
Algorithm 2 across processes, checkpoints and a kill -9 / restart."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from conftest import Procs, read_json, trainer_args, wait_until
from training_configs import TINY, with_trainer

pytestmark = pytest.mark.ros


def _diag(mon: Path) -> dict[str, str]:
    try:
        return read_json(mon)["diagnostics"]
    except (OSError, ValueError):
        return {}


def test_short_training_run(procs: Procs, tmp_path: Path) -> None:
    ckpt = tmp_path / "ckpt"
    cfg = with_trainer(TINY, checkpoint_interval=2.0, max_backlog=None)
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    out = tmp_path / "actor.json"
    actor = procs.script("actor", "rt_actor", "--worker", "w0", "--episodes", "12", "--step-delay", "0.03",
                         "--out", str(out))
    assert actor.wait(300) == 0, actor.tail() + "\n" + trainer.tail()
    res = read_json(out)
    sent = res["sent"]
    assert sent == sum(e["length"] for e in res["episodes"]) and res["processed"] == sent
    assert wait_until(lambda: _diag(mon).get("transitions") == str(sent), 30), _diag(mon)
    d = _diag(mon)
    # every published transition received and stored, nothing rejected or lost
    assert d["received_w0"] == str(sent) and d["accepted"] == str(sent)
    assert d["rejected"] == "0" and d["lost"] == "0"
    assert d["episodes"] == "12" and math.isfinite(float(d["return_mean"]))
    # Algorithm 2 ran: dictionary built, finite LS2BR solution, actor updates
    assert int(d["dictionary_size"]) > 0
    assert math.isfinite(float(d["critic_residual"])) and d["critic_weights_finite"] == "true"
    assert int(d["critic_updates"]) == sent - 100 + 1  # one per transition from the warm-up on
    assert int(d["actor_updates"]) >= 2 and math.isfinite(float(d["alpha"]))
    # new policy versions reached the actor (hot-swapped between steps)
    assert len(res["versions_used"]) >= 3 and res["swaps"] >= 2
    assert max(res["versions_used"]) > 0
    # a checkpoint appeared and restores the agent with its buffer
    assert wait_until(lambda: (ckpt / "LATEST").exists(), 10)
    trainer.stop()
    from klsac_ros.training.resume import load_latest

    resumed = load_latest(ckpt)
    assert resumed is not None
    assert resumed.agent.env_steps == sent and len(resumed.agent.buffer) == sent  # final checkpoint at SIGINT
    assert resumed.state["worker_next_seq"] == {"w0": sent}


@pytest.mark.serial  # the worker must still be acting when the restarted trainer is up
def test_sigkill_and_resume(procs: Procs, tmp_path: Path) -> None:
    ckpt = tmp_path / "ckpt"
    interval = 1.5
    cfg = with_trainer(TINY, checkpoint_interval=interval)
    targs = trainer_args(ckpt, cfg)
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *targs)
    trainer.wait_for("trainer_node: run", 90)
    out = tmp_path / "actor.json"
    # ~40 steps/s for 30 episodes: long enough to kill and restart the trainer meanwhile
    actor = procs.script("actor", "rt_actor", "--worker", "w0", "--episodes", "30", "--step-delay", "0.025",
                         "--out", str(out), "--wait-processed", "120")
    from klsac_ros.training.resume import latest_generation, load_latest

    # wait for a checkpoint taken after the warm-up (the dictionary exists)
    def trained_checkpoint() -> bool:
        try:
            r = load_latest(ckpt)
        except Exception:  # noqa: BLE001 - being replaced right now
            return False
        return r is not None and len(r.agent.dictionary) > 0

    assert wait_until(trained_checkpoint, 120, period=0.5), trainer.tail()
    wait_until(lambda: False, interval * 0.7)  # a little more data after that checkpoint
    trainer.kill9()
    before = load_latest(ckpt)
    assert before is not None
    gen_before = latest_generation(ckpt)
    assert gen_before is not None
    ck_steps = before.agent.env_steps
    ck_seq = before.state["worker_next_seq"]["w0"]
    wait_until(lambda: False, 1.0)  # the worker keeps acting while the trainer is down

    trainer2 = procs.node("trainer2", "klsac_ros", "trainer_node", *targs)
    trainer2.wait_for(f"resumed run {before.state['run_id']} from", 90)
    trainer2.wait_for("reconnected after the resume", 60)
    line = next(ln for ln in trainer2.output.splitlines() if "reconnected after the resume" in ln)
    lost = int(line.split(": ")[-1].split(" transitions lost")[0])
    assert actor.wait(300) == 0, actor.tail() + "\n" + trainer2.tail()
    res = read_json(out)
    assert res["processed"] == res["sent"]
    trainer2.stop()
    final = load_latest(ckpt)
    assert final is not None
    # resumed from the checkpoint: everything up to it kept, then only the lost gap missing
    assert final.state["run_id"] == before.state["run_id"] and final.state["restarts"] == 1
    assert final.agent.env_steps == ck_steps + (res["sent"] - ck_seq - lost)
    assert final.agent.critic_updates > before.agent.critic_updates
    # the loss is bounded by what the worker produced in one interval plus the downtime
    assert 0 < lost < res["sent"] - ck_seq
    print(json.dumps({"checkpoint_transitions": ck_steps, "lost": lost, "sent": res["sent"]}))


def test_two_workers_feed_one_trainer(procs: Procs, tmp_path: Path) -> None:
    cfg = with_trainer(TINY, max_backlog=None)
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(None, cfg, ("w0", "w1")))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    actors = {
        w: procs.script(f"actor_{w}", "rt_actor", "--worker", w, "--episodes", "6", "--first-seed", str(10 * i),
                        "--actor-seed", str(i), "--step-delay", "0.03", "--until-trained", "40",
                        "--out", str(tmp_path / f"{w}.json"))
        for i, w in enumerate(("w0", "w1"))
    }
    for a in actors.values():
        assert a.wait(300) == 0, a.tail() + "\n" + trainer.tail()
    res = {w: read_json(tmp_path / f"{w}.json") for w in actors}
    total = sum(r["sent"] for r in res.values())
    assert wait_until(lambda: _diag(mon).get("transitions") == str(total), 30), _diag(mon)
    d = _diag(mon)
    for w, r in res.items():
        assert d[f"received_{w}"] == str(r["sent"]) and r["processed"] == r["sent"]
        assert max(r["versions_used"]) > 0  # both workers act with trained versions
    assert d["episodes"] == str(sum(len(r["episodes"]) for r in res.values()))
    assert d["lost"] == "0" and d["rejected"] == "0"
    assert int(d["critic_updates"]) == total - 100 + 1


def test_a_failed_checkpoint_write_is_logged_and_retried(procs: Procs, tmp_path: Path) -> None:
    """Issue 16 #3: the checkpoint directory replaced by a file mid-run. Each failed write
    is logged as an error (an error after info lines once killed the training thread in
    rclpy's logger), training goes on, and once the directory is back the next interval
    writes a generation again."""
    ckpt = tmp_path / "ckpt"
    cfg = with_trainer(TINY, checkpoint_interval=1.0, max_backlog=None)
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
    trainer.wait_for("trainer_node: run", 90)
    mon = tmp_path / "monitor.json"
    procs.script("monitor", "rt_monitor", "--out", str(mon))
    out = tmp_path / "actor.json"
    actor = procs.script("actor", "rt_actor", "--worker", "w0", "--episodes", "40", "--step-delay", "0.03",
                         "--out", str(out))
    assert wait_until(lambda: (ckpt / "LATEST").exists(), 60), trainer.tail()
    moved = tmp_path / "ckpt.moved"
    ckpt.rename(moved)
    ckpt.write_text("not a directory")
    trainer.wait_for("checkpoint failed", 30)
    steps_then = int(_diag(mon).get("transitions", "0"))
    ckpt.unlink()
    moved.rename(ckpt)
    gen = (ckpt / "LATEST").read_text()
    assert wait_until(lambda: (ckpt / "LATEST").read_text() != gen, 30), trainer.tail()  # written again
    assert actor.wait(300) == 0, actor.tail() + "\n" + trainer.tail()
    res = read_json(out)
    assert res["processed"] == res["sent"]  # the training thread kept consuming
    assert wait_until(lambda: _diag(mon).get("transitions") == str(res["sent"]), 30), _diag(mon)
    assert int(_diag(mon)["transitions"]) > steps_then
    assert trainer.alive()
