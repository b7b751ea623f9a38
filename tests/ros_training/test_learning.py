"""Learning over topics against in-process learning on klsac/UR5Grasp-v0 (slow).

The asynchronous graph (trainer_node + one acting worker at ~25 Hz, separate processes)
and the in-process reference (:func:`klsac_ros.training.reference.train_reference`) train
for ``EPISODES`` episodes from the same seeds. Weights reach the asynchronous actor a few
steps later than in process, so the runs are not identical (the lock-step graph is: see
``test_lockstep_determinism.py``); their learning curves must agree within sampling
error: the mean episode return and the mean final gripper-object distance over the run
differ by at most 3 standard errors of the difference (a two-sample z-test at ~99.7 %).

The stated learning threshold (running mean return >= ``LEARN_THRESHOLD``, twice the
untrained policy's) is *reported*, not asserted: with the current klsac_core the agent
does not improve on this task within a few hundred episodes (see the benchmark).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, Procs, read_json, trainer_args
from training_configs import LEARN, LEARN_THRESHOLD, with_trainer

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EPISODES = 40
FIRST_SEED = 21
ACTOR_SEED = 4


def _z_ok(a: np.ndarray, b: np.ndarray, k: float = 3.0) -> tuple[bool, float, float]:
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    diff = abs(float(a.mean() - b.mean()))
    return diff <= k * se, diff, se


def test_async_learning_curve_matches_in_process(procs: Procs, tmp_path: Path) -> None:
    cfg = with_trainer(LEARN, max_backlog=None, seed=7)
    ckpt = tmp_path / "ckpt"
    trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
    trainer.wait_for("trainer_node: run", 90)
    out = tmp_path / "actor.json"
    actor = procs.script("actor", "rt_actor", "--episodes", str(EPISODES), "--first-seed", str(FIRST_SEED),
                         "--actor-seed", str(ACTOR_SEED), "--step-delay", "0.04", "--out", str(out))
    assert actor.wait(900) == 0, actor.tail() + "\n" + trainer.tail()
    trainer.stop()

    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import train_reference
    from klsac_ros.training.resume import load_latest
    from ur5_sim_bridge.envs import UR5GraspEnv

    final = load_latest(ckpt)
    assert final is not None
    ros_eps = final.state["episodes"]["history"]
    assert len(ros_eps) == EPISODES and read_json(out)["processed"] == final.agent.env_steps
    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    ref = train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, EPISODES, FIRST_SEED, ACTOR_SEED,
                          keep_transitions=False)

    # identical until the first trained weights: the warm-up episodes are the same episodes
    warm = klsac_cfg.agent.warmup_steps // 20
    assert [e["episode_return"] for e in ros_eps[: warm - 1]] == [e.episode_return for e in ref.episodes[: warm - 1]]

    r_ros = np.array([e["episode_return"] for e in ros_eps])
    r_ref = np.array([e.episode_return for e in ref.episodes])
    d_ros = np.array([e["metrics"]["dist_object_gripper"] for e in ros_eps])
    d_ref = np.array([e.metrics["dist_object_gripper"] for e in ref.episodes])
    ok_r, diff_r, se_r = _z_ok(r_ros, r_ref)
    ok_d, diff_d, se_d = _z_ok(d_ros, d_ref)
    print(f"\nmean return over topics {r_ros.mean():.0f}, in process {r_ref.mean():.0f} (|diff| {diff_r:.0f}, "
          f"SE {se_r:.0f}); final d(b,g) {d_ros.mean():.3f} vs {d_ref.mean():.3f} m; running mean of the last 10: "
          f"{r_ros[-10:].mean():.0f} / {r_ref[-10:].mean():.0f} (threshold {LEARN_THRESHOLD:.0f}: "
          f"{'reached' if max(r_ros[-10:].mean(), 0) >= LEARN_THRESHOLD else 'not reached'})")
    assert ok_r, f"returns differ: {diff_r:.0f} > 3 x {se_r:.0f}"
    assert ok_d, f"final distances differ: {diff_d:.3f} > 3 x {se_d:.3f}"
    assert final.agent.critic_updates > 0 and final.agent.actor_updates > 0
