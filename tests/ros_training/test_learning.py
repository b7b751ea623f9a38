"""Learning over topics on klsac/UR5Grasp-v0, against in-process learning (slow).

1. ``test_lockstep_graph_learns_to_approach`` -- the full graph (sim_node + policy_node in
   training mode + trainer_node, three processes, lock-step schedule) trains with the
   recipe of ``config/trainer.yaml`` (= ``config/klsac.yaml``) for ``LEARN_EPISODES``
   episodes. Stated success (``training_configs.first_approach``; the paper's Fig. 2 / Table 3
   metric, the gripper-cube distance at the end of each episode): some 25 consecutive
   episodes end on average within 0.22 m of the cube with at most 25 % of them ending in a
   table contact. The untrained policy ends ~0.31-0.38 m away (the uniform
   random policy 0.38 m) with ~25 % collisions. This is *approach*, not grasping: no
   episode grasps the cube yet (README, status). In process, the seed triples (trainer,
   first reset, actor) (7, 21, 4), (3, 5, 2), (0, 0, 0), (1, 10, 1) first meet it at
   episodes 141, 163, 134 and 131 (~1 min each). The lock-step run must equal the in-process run
   (:func:`klsac_ros.training.reference.train_reference`) episode for episode, so "matches
   in-process training" holds with zero tolerance.
2. ``test_async_learning_curve_matches_in_process`` -- the asynchronous graph (trainer +
   one acting worker at ~25 Hz) against the in-process reference from the same seeds.
   Weights reach the asynchronous actor a few steps later than in process, so the runs
   are not identical; their curves must agree within sampling error: mean episode return
   and mean final gripper-object distance differ by at most 3 standard errors of the
   difference (a two-sample z-test at ~99.7 %).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, Procs, read_json, run_lockstep_graph, trainer_args
from training_configs import LEARN, WINDOW, approach_from_history, first_approach, with_trainer

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LEARN_EPISODES = 250
TRAINER_SEED, LEARN_FIRST_SEED, LEARN_ACTOR_SEED = 7, 21, 4

EPISODES = 40
FIRST_SEED = 21
ACTOR_SEED = 4


def test_first_approach_by_hand() -> None:
    d = np.array([0.5] * 10 + [0.1] * 5 + [0.2] * 10)
    c = np.array([False] * 12 + [True] * 3 + [False] * 10)
    # windows of 5 (1-based last episode): 14 is close enough (mean 0.18) but has 2/5
    # collisions, 15-18 have 2-3; 19 (episodes 15-19: 0.1, 0.2 x 4 -> 0.18 m, 1/5) is the first
    assert first_approach(d, c, window=5) == 19
    assert first_approach(d, np.ones_like(c), window=5) is None
    assert first_approach(np.full(4, 0.1), np.zeros(4, dtype=bool), window=5) is None


def test_lockstep_graph_learns_to_approach(procs: Procs, tmp_path: Path) -> None:
    cfg = with_trainer({}, mode="lockstep", seed=TRAINER_SEED, checkpoint_interval=120.0)
    ckpt, sent, _ = run_lockstep_graph(procs, tmp_path, cfg, LEARN_EPISODES, LEARN_FIRST_SEED, LEARN_ACTOR_SEED,
                                       1800)

    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import train_reference
    from klsac_ros.training.resume import load_latest
    from klsac_ros.training.threads import limit_threads
    from ur5_sim_bridge.envs import UR5GraspEnv

    final = load_latest(ckpt)
    assert final is not None
    ros_eps = final.state["episodes"]["history"]
    assert len(ros_eps) == LEARN_EPISODES and final.agent.env_steps == sent
    d = np.array([e["metrics"]["dist_object_gripper"] for e in ros_eps])
    collided = np.array([e["terminated"] and not e["final_success"] for e in ros_eps])
    hit = approach_from_history(ros_eps)
    print(f"\nover topics: untrained (first {WINDOW}) final d(b,g) {d[:WINDOW].mean():.3f} m, collisions "
          f"{collided[:WINDOW].mean():.2f}; approach criterion first met at episode {hit}; last {WINDOW}: "
          f"{d[-WINDOW:].mean():.3f} m, collisions {collided[-WINDOW:].mean():.2f}; "
          f"{len(final.agent.dictionary)} atoms, {final.agent.actor_updates} actor steps")
    assert d[:WINDOW].mean() > 0.28  # the untrained policy is far from it
    assert hit is not None, f"not met within {LEARN_EPISODES} episodes"

    limit_threads(1, 1)
    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    ref = train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, LEARN_EPISODES, LEARN_FIRST_SEED,
                          LEARN_ACTOR_SEED, keep_transitions=False)
    assert [e["episode_return"] for e in ros_eps] == [e.episode_return for e in ref.episodes]
    assert [e["length"] for e in ros_eps] == [e.length for e in ref.episodes]
    assert d.tolist() == [e.metrics["dist_object_gripper"] for e in ref.episodes]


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
          f"SE {se_r:.0f}); final d(b,g) {d_ros.mean():.3f} vs {d_ref.mean():.3f} m")
    assert ok_r, f"returns differ: {diff_r:.0f} > 3 x {se_r:.0f}"
    assert ok_d, f"final distances differ: {diff_d:.3f} > 3 x {se_d:.3f}"
    assert final.agent.critic_updates > 0 and final.agent.actor_updates > 0
