"""Lock-step training over topics is the in-process reference, bit for bit.

trainer_node (``trainer.mode: lockstep``) and an acting worker in separate processes; the
worker waits for ``/klsac/trainer/progress`` before each control step. The same seeds in
process (:func:`klsac_ros.training.reference.train_reference`) must give identical episode
returns, identical policy versions per step and identical final actor weights.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import ROOT, Procs, read_json, trainer_args
from training_configs import TINY, with_trainer

pytestmark = pytest.mark.ros

EPISODES = 8
FIRST_SEED = 3
ACTOR_SEED = 5


def test_lockstep_run_equals_in_process_reference(procs: Procs, tmp_path: Path) -> None:
    cfg = with_trainer(TINY, mode="lockstep", seed=11, checkpoint_interval=0.0)
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
    trainer.wait_for("lockstep schedule", 90)
    out = tmp_path / "actor.json"
    actor = procs.script("actor", "rt_actor", "--lockstep", "--episodes", str(EPISODES), "--first-seed",
                         str(FIRST_SEED), "--actor-seed", str(ACTOR_SEED), "--out", str(out))
    assert actor.wait(300) == 0, actor.tail() + "\n" + trainer.tail()
    ros = read_json(out)
    trainer.stop()

    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import train_reference
    from klsac_ros.training.resume import load_latest
    from klsac_ros.training.threads import limit_threads
    from ur5_sim_bridge.envs import UR5GraspEnv

    limit_threads(1, 1)
    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    ref = train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, EPISODES, FIRST_SEED, ACTOR_SEED)
    assert ref.agent is not None

    assert [e["return"] for e in ros["episodes"]] == [e.episode_return for e in ref.episodes]
    assert [e["length"] for e in ros["episodes"]] == [e.length for e in ref.episodes]
    assert ros["versions_used"] == sorted({t.policy_version for t in ref.transitions})
    assert ros["sent"] == len(ref.transitions) and ros["processed"] == ros["sent"]
    # the version of the last action (an actor update on the last transition comes after it)
    assert ros["final_version"] == ref.transitions[-1].policy_version > 0

    final = load_latest(ckpt)
    assert final is not None
    agent = final.agent
    assert agent.actor_updates == ref.agent.actor_updates
    assert agent.env_steps == ref.agent.env_steps and agent.critic_updates == ref.agent.critic_updates
    assert len(agent.dictionary) == len(ref.agent.dictionary) > 0
    for (name, p), q in zip(agent.actor.state_dict().items(), ref.agent.actor.state_dict().values()):
        assert torch.equal(p, q), name
    for w, w_ref in zip(agent.w, ref.agent.w):
        assert (w == w_ref).all()
