"""sim_node + (object_localizer +) policy_node as separate processes complete evaluation
episodes over topics, and match the in-process evaluation of the same checkpoint.

Tolerances (stated):
* ground-truth object pose, lock-step: **exact** -- per episode the same success flag,
  length, return and final distances (to 1e-9) as ``klsac_core.training.evaluate`` on the
  same seeds: the node builds the same float32 state, maps the action the same way and the
  simulator executes the same absolute targets;
* perception in the loop (ArUco + depth, ~1 mm error): every episode completes (no stall),
  the success rate is within one episode of the in-process rate, and the mean final
  gripper-object distance within 3 cm of it.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SEEDS = list(range(3000, 3006))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory, workspace: Path) -> Path:
    """A small KLSAC checkpoint trained here (12 episodes, tiny dictionary and actor)."""
    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict
    from klsac_core.training import train
    from ur5_sim_bridge.envs import UR5GraspEnv

    cfg = config_from_dict({
        "kernel": {"max_size": 64},
        "critic": {"batch_size": 64},
        "actor": {"batch_size": 64, "hidden_sizes": [64, 64]},
        "agent": {"warmup_steps": 100},
        "buffer": {"capacity": 5000},
    })
    env = UR5GraspEnv()
    try:
        agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)
        train(env, agent, 12, seed=0)
        path = tmp_path_factory.mktemp("trained") / "checkpoint"
        agent.save(path)
    finally:
        env.close()
    return path


@pytest.fixture(scope="module")
def in_process(trained: Path) -> list[dict[str, Any]]:
    from klsac_ros.demo import evaluate_in_process

    return evaluate_in_process(trained, SEEDS)


def _over_topics(profile: str, checkpoint: Path, seeds: list[int], out: Path, timeout: float) -> dict[str, Any]:
    cmd = [
        str(ROOT / "bin" / "klsac-run"), "-m", "klsac_ros.demo", "--profile", profile, "--checkpoint",
        str(checkpoint), "--episodes", str(len(seeds)), "--seed", str(seeds[0]), "--out", str(out), "--no-plot",
    ]
    proc = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ), capture_output=True, text=True, timeout=timeout)
    logs = "\n".join(f"--- {f.name}\n{f.read_text()[-2000:]}" for f in sorted((out / "logs").glob("*.log")))
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}\n{logs}"
    return json.loads((out / "summary.json").read_text())


@pytest.mark.ros
@pytest.mark.slow
def test_ground_truth_lockstep_equals_in_process(domain_id: int, trained: Path, in_process: list[dict[str, Any]],
                                                 tmp_path: Path) -> None:
    report = _over_topics("sim_ground_truth", trained, SEEDS, tmp_path, 300)
    episodes = report["episodes"]
    assert [e["seed"] for e in episodes] == SEEDS
    for topic, ref in zip(episodes, in_process):
        assert not topic["stalled"]
        assert topic["success"] == ref["success"], (topic, ref)
        assert topic["length"] == ref["length"], (topic, ref)
        assert topic["episode_return"] == pytest.approx(ref["episode_return"], rel=1e-9, abs=1e-9)
        assert topic["final_gripper_object_distance"] == pytest.approx(ref["final_gripper_object_distance"], abs=1e-9)
        assert topic["final_object_target_distance"] == pytest.approx(ref["final_object_target_distance"], abs=1e-9)
    s = report["summary"]
    # One command per control step is proven by the equal outcomes above (a missing or
    # duplicated command changes the episode). The JointIncrement records are a monitoring
    # stream over DDS: every state is either recorded or reported as unanswered, never both,
    # never twice; a lost record (CI has seen them under load) is counted, not hidden.
    steps = sum(e["length"] for e in episodes)
    assert s["commands"] + s["unanswered_states"] == steps, episodes
    assert s["unanswered_states"] <= 0.05 * steps, [(e["seed"], e["unanswered_steps"]) for e in episodes]
    assert s["place_success"] == np.mean([r["success"] for r in in_process])


@pytest.mark.ros
@pytest.mark.slow
def test_perception_in_the_loop_completes_episodes(domain_id: int, trained: Path,
                                                   in_process: list[dict[str, Any]], tmp_path: Path) -> None:
    seeds = SEEDS[:2]
    report = _over_topics("sim", trained, seeds, tmp_path, 400)
    episodes = report["episodes"]
    ref = in_process[: len(seeds)]
    assert len(episodes) == len(seeds)
    for e in episodes:
        assert not e["stalled"] and (e["truncated"] or e["terminated"]), e
    n = len(seeds)
    topic_rate = np.mean([e["success"] for e in episodes])
    ref_rate = np.mean([r["success"] for r in ref])
    assert abs(topic_rate - ref_rate) <= 1.0 / n + 1e-12
    d_topic = np.mean([e["final_gripper_object_distance"] for e in episodes])
    d_ref = np.mean([r["final_gripper_object_distance"] for r in ref])
    assert abs(d_topic - d_ref) < 0.03, (d_topic, d_ref)
    assert report["summary"]["commands"] >= sum(e["length"] for e in episodes) - n


def test_republished_states_are_not_progress(workspace: Path) -> None:
    """The stall watchdog of an episode counts distinct states: the lock-step sim republishes
    an unanswered state (same stamp) every republish_period, which must not keep an episode
    that no command advances alive forever."""
    from klsac_interfaces.msg import TaskStatus
    from klsac_ros.evaluation import distinct_steps
    from ur5_sim_bridge.conversions import ns_to_time

    def status(stamp_ns: int) -> Any:
        msg = TaskStatus()
        msg.header.stamp = ns_to_time(stamp_ns)
        return msg

    same = [status(41_666_667)] * 5
    assert distinct_steps(same) == 1
    assert distinct_steps([*same, status(83_333_334), status(83_333_334), status(125_000_001)]) == 3
    assert distinct_steps([]) == 0
