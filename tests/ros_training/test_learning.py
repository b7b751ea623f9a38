"""Learning over topics on klsac/UR5Grasp-v0, against in-process learning (slow).

1. ``test_lockstep_graph_learns_to_place`` -- the full graph (sim_node + policy_node in
   training mode + trainer_node, three processes, lock-step schedule) trains with the
   learning configuration of ``config/trainer.yaml`` (= ``config/klsac.yaml``) from
   ``DEMO_EPISODES`` demonstration episodes in a rosbag2 bag (the scripted expert with
   action noise of std 0.1, written as ``sim_node`` would publish them;
   ``trainer_node demo_bags:=``, the path a cell's teleoperated demonstrations take; the
   label is the recorded command), ``PRETRAIN_STEPS`` behaviour-cloning steps, then
   ``LEARN_EPISODES`` KLSAC episodes over topics. Stated success: the final policy,
   deterministic, places the cube on at least ``MIN_PLACED`` of ``EVAL_LAYOUTS`` held-out
   layouts (reset seeds ``EVAL_SEED + i``, never used for demonstrations or training; an
   untrained policy places none). In process the same run places 32/40 (fewer demonstrations
   and steps than ``config/klsac.yaml`` so that it fits the CI budget; with those,
   ``benchmarks/results/learning_success.md``). The lock-step run must equal the
   in-process run (:func:`klsac_ros.training.reference.train_reference` with the same bag)
   episode for episode, with zero tolerance, although the robot program starts stopped
   (the policy node refuses its first decisions; refusing must draw no action) and the
   simulator re-sends its state whenever the trainer is slow (a re-sent copy of an old
   state must never cause a second reset).
2. ``test_async_learning_curve_matches_in_process`` -- the asynchronous graph (trainer +
   one acting worker at ~25 Hz) against the in-process reference from the same seeds.
   Weights reach the asynchronous actor a few steps later than in process, so the runs
   are not identical; their curves must agree within sampling error: mean episode return
   and mean final gripper-object distance differ by at most 3 standard errors of the
   difference (a two-sample z-test at ~99.7 %).
"""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, Procs, read_json, run_lockstep_graph, trainer_args
from training_configs import LEARN, first_approach, with_trainer

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DEMO_EPISODES = 100
PRETRAIN_STEPS = 3000
LEARN_EPISODES = 25
EVAL_LAYOUTS, EVAL_SEED, MIN_PLACED = 40, 1_000_000, 24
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


def _placed(policy: object, layouts: int, seed0: int) -> int:
    from klsac_core.training import evaluate
    from ur5_sim_bridge.envs import UR5GraspEnv

    env = UR5GraspEnv()
    try:
        return sum(e.final_distances["dist_object_target"] <= env.cfg.success_tolerance  # on the target at the end
                   for e in evaluate(env, policy, layouts, seed=seed0))  # type: ignore[arg-type]
    finally:
        env.close()


def test_lockstep_graph_learns_to_place(procs: Procs, tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    import torch

    from klsac_ros.bag.dataset import load_bag_dataset
    from klsac_ros.bag.rollouts import EpisodeSpec, write_rollout_bag
    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import ReferenceRun, train_reference
    from klsac_ros.training.resume import load_latest
    from klsac_ros.training.threads import limit_threads
    from ur5_sim_bridge.envs import UR5GraspEnv

    bag = tmp_path / "demos"
    write_rollout_bag(bag, [EpisodeSpec("noisy", 0.1, seed=500_000 + i) for i in range(DEMO_EPISODES)], rng_seed=3)
    cfg = with_trainer({"klsac": {"agent": {"demo_episodes": DEMO_EPISODES},
                                  "actor": {"bc_pretrain_steps": PRETRAIN_STEPS}}},
                       mode="lockstep", seed=TRAINER_SEED, checkpoint_interval=120.0)
    limit_threads(1, 1)
    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    demos, _ = load_bag_dataset([bag])
    # The in-process reference takes nothing from the graph, so (as in the async test
    # below) it trains in a niced thread of this otherwise idle process while the graph
    # runs, not after it; lock-step results do not depend on timing.
    thread_id: list[int] = []

    def reference_run() -> ReferenceRun:
        thread_id.append(threading.get_native_id())
        _renice_thread(thread_id[0], 10)
        return train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, LEARN_EPISODES, LEARN_FIRST_SEED,
                               LEARN_ACTOR_SEED, keep_transitions=False, demonstrations=demos)

    with ThreadPoolExecutor(1) as pool:
        reference = pool.submit(reference_run)
        try:
            ckpt, sent, trainer = run_lockstep_graph(procs, tmp_path, cfg, LEARN_EPISODES, LEARN_FIRST_SEED,
                                                     LEARN_ACTOR_SEED, 900, trainer_extra=("-p", f"demo_bags:={bag}"),
                                                     late_program=True)
        finally:
            for tid in thread_id:
                _renice_thread(tid, os.getpriority(os.PRIO_PROCESS, 0))
        ref = reference.result()
    assert f"demonstrations: {DEMO_EPISODES} episodes" in trainer.output

    final = load_latest(ckpt)
    assert final is not None
    ros_eps = final.state["episodes"]["history"]
    assert len(ros_eps) == LEARN_EPISODES and final.agent.demo_episodes == DEMO_EPISODES
    assert final.agent.env_steps == sent + final.agent.demo_size
    placed = _placed(final.agent.policy(), EVAL_LAYOUTS, EVAL_SEED)
    print(f"\nover topics: {DEMO_EPISODES} demonstrations + {LEARN_EPISODES} episodes; the final policy places "
          f"{placed}/{EVAL_LAYOUTS} held-out layouts; {len(final.agent.dictionary)} atoms, "
          f"{final.agent.actor_updates} actor steps")
    assert placed >= MIN_PLACED, f"placed {placed}/{EVAL_LAYOUTS} < {MIN_PLACED}"

    assert [e["episode_return"] for e in ros_eps] == [e.episode_return for e in ref.episodes]
    assert [e["length"] for e in ros_eps] == [e.length for e in ref.episodes]
    # the same final actor, bit for bit (so the same held-out placements)
    assert ref.agent is not None and ref.agent.actor_updates == final.agent.actor_updates
    ours, theirs = final.agent.actor.state_dict(), ref.agent.actor.state_dict()
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)


def _z_ok(a: np.ndarray, b: np.ndarray, k: float = 3.0) -> tuple[bool, float, float]:
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    diff = abs(float(a.mean() - b.mean()))
    return diff <= k * se, diff, se


def _renice_thread(tid: int, nice: int) -> None:
    """Nice value of one thread of this process (Linux: ``setpriority`` on a thread id
    applies to that thread only); a refused change (unprivileged, other OS) is ignored."""
    try:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except (AttributeError, OSError):
        pass


@pytest.mark.serial  # the trainer's lag behind a real-time actor is measured
def test_async_learning_curve_matches_in_process(procs: Procs, tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from klsac_ros.training.config import load_training_config
    from klsac_ros.training.reference import ReferenceRun, train_reference
    from klsac_ros.training.resume import load_latest
    from ur5_sim_bridge.envs import UR5GraspEnv

    cfg = with_trainer(LEARN, max_backlog=None, seed=7)
    klsac_cfg, trainer_cfg = load_training_config(ROOT / "config" / "trainer.yaml", cfg)
    ckpt = tmp_path / "ckpt"
    # The in-process reference takes nothing from the graph (its env, agent and actor draw
    # from their own seeded generators only), so it runs in a thread of this otherwise
    # idle process while the graph trains, not after it. While the graph runs the thread
    # is niced: on a busy machine it must not slow the trainer, whose lag behind the actor
    # is what this test measures; it gets its normal priority back once the graph is done.
    thread_id: list[int] = []

    def reference_run() -> ReferenceRun:
        thread_id.append(threading.get_native_id())
        _renice_thread(thread_id[0], 10)
        return train_reference(UR5GraspEnv(), klsac_cfg, trainer_cfg, EPISODES, FIRST_SEED, ACTOR_SEED,
                               keep_transitions=False)

    with ThreadPoolExecutor(1) as pool:
        reference = pool.submit(reference_run)
        try:
            trainer = procs.node("trainer", "klsac_ros", "trainer_node", *trainer_args(ckpt, cfg))
            trainer.wait_for("trainer_node: run", 90)
            out = tmp_path / "actor.json"
            actor = procs.script("actor", "rt_actor", "--episodes", str(EPISODES), "--first-seed", str(FIRST_SEED),
                                 "--actor-seed", str(ACTOR_SEED), "--step-delay", "0.04", "--out", str(out))
            assert actor.wait(900) == 0, actor.tail() + "\n" + trainer.tail()
            trainer.stop()
        finally:
            for tid in thread_id:
                _renice_thread(tid, os.getpriority(os.PRIO_PROCESS, 0))
        ref = reference.result()

    final = load_latest(ckpt)
    assert final is not None
    ros_eps = final.state["episodes"]["history"]
    assert len(ros_eps) == EPISODES and read_json(out)["processed"] == final.agent.env_steps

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
