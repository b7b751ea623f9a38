"""Resume: a run killed between checkpoints continues from its last one to the same count."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from bench_helpers import ROOT, dev_config

from klsac_bench.config import BenchConfig
from klsac_bench.context import InjectedCrash
from klsac_bench.episode_log import RunLog
from klsac_bench.runner import Job, plan_jobs, run_job


def _job(cfg: BenchConfig, algo: str, task: str = "grasp") -> Job:
    return next(j for j in plan_jobs(cfg) if j.algo.name == algo and j.task.name == task)


def _cli(tmp_path: Path, data: dict) -> tuple[list[str], dict[str, str]]:
    """``bench run`` command line and environment for the bench config ``data``."""
    conf = tmp_path / f"{data['bench']['name']}.yaml"
    conf.write_text(yaml.safe_dump(data, sort_keys=False))
    cmd = [sys.executable, "-m", "klsac_bench", "run", "--config", str(conf),
           "--out", str(tmp_path / "out"), "--no-progress", "--no-report"]
    return cmd, {**os.environ, "PYTHONPATH": os.pathsep.join(str(ROOT / "src" / p) for p in ("klsac_core", "klsac_bench"))}


def _wait_for_episodes(proc: subprocess.Popen, log_path: Path, n: int, timeout: float = 60) -> None:
    """Poll until the run log holds ``n`` committed episodes (or the process ends)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if log_path.exists() and RunLog.load(log_path).n_episodes >= n:
            return
        time.sleep(0.05)


@pytest.mark.parametrize("algo", ["sac", "random"])
def test_crash_then_resume_reaches_same_count(tmp_path: Path, algo: str) -> None:
    cfg = dev_config(tmp_path, episodes=6, reference_episodes=6, checkpoint_every=2)
    job = _job(cfg, algo)
    log_path = Path(job.run_dir) / "log.json"
    with pytest.raises(InjectedCrash):
        run_job(job, crash_after=5)  # dies during episode 6's bookkeeping, after ckpt 4
    partial = RunLog.load(log_path)
    assert partial.n_episodes == 4 and partial.checkpoint == "ckpt_0000004"
    assert sorted(p.name for p in Path(job.run_dir).glob("ckpt_*")) == ["ckpt_0000004"]
    assert not partial.evaluation

    result = run_job(job)
    assert result.ok and not result.skipped and result.n_episodes == 6
    final = RunLog.load(log_path)
    assert final.column("episode").tolist() == [1, 2, 3, 4, 5, 6]
    assert final.episodes[:4] == partial.episodes  # history kept verbatim
    assert np.all(np.diff(final.column("env_steps")) > 0)
    assert np.all(np.diff(final.column("wall_time")) >= 0)
    assert final.checkpoint == "ckpt_0000006" and final.evaluation["ground_truth"]

    again = run_job(job)
    assert again.skipped and RunLog.load(log_path).n_episodes == 6

    longer = dataclasses.replace(job, target_episodes=8)  # split run: continue a finished one
    assert run_job(longer).n_episodes == 8
    assert RunLog.load(log_path).episodes[:6] == final.episodes


def test_sigkill_then_rerun_via_cli(tmp_path: Path) -> None:
    # killed once 2 episodes are logged (one SAC episode and its checkpoint take far longer
    # than the 0.05 s poll): the rerun resumes from checkpoint 2 with 6 episodes still to run
    episodes = 8
    cfg = dev_config(tmp_path, episodes=episodes, checkpoint_every=2,
                     transfer={"enabled": False})
    data = {
        "bench": {
            "name": "kill", "runs_dir": cfg.runs_dir, "env_imports": list(cfg.env_imports),
            "tasks": [{"name": "grasp", "env_id": "klsac_bench/PendulumGraspDev-v0"}],
            "seeds": [0], "episodes": episodes, "checkpoints": [3],
            "window": {"before": 1, "after": 2}, "checkpoint_every": 2, "workers": 0,
            "transfer": {"enabled": False},
            "algorithms": {"sac": {"kind": "sb3", "sb3_class": "SAC",
                                   "kwargs": {"learning_starts": 0, "batch_size": 32}}},
        }
    }
    cmd, env = _cli(tmp_path, data)
    log_path = Path(cfg.runs_dir) / "grasp" / "sac" / "seed_0" / "log.json"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        _wait_for_episodes(proc, log_path, 2)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    killed = RunLog.load(log_path)
    assert 2 <= killed.n_episodes < episodes  # really interrupted
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    final = RunLog.load(log_path)
    assert final.column("episode").tolist() == list(range(1, episodes + 1))
    assert final.episodes[: killed.n_episodes] == killed.episodes


def test_killing_only_the_parent_ends_its_workers(tmp_path: Path) -> None:
    """``kill -9 <bench run pid>`` (not its process group): the spawned worker notices at
    the next episode and exits instead of writing the run directory on its own; the rerun
    then resumes the run to the exact episode count."""
    cfg = dev_config(tmp_path, episodes=400, checkpoint_every=2, transfer={"enabled": False})
    data = {
        "bench": {
            "name": "orphan", "runs_dir": cfg.runs_dir, "env_imports": list(cfg.env_imports),
            "tasks": [{"name": "grasp", "env_id": "klsac_bench/PendulumGraspDev-v0"}],
            "seeds": [0], "episodes": 400, "reference_episodes": 400, "checkpoints": [3],
            "window": {"before": 1, "after": 2}, "checkpoint_every": 2, "workers": 1,
            "transfer": {"enabled": False},
            "algorithms": {"random": {"kind": "random"}},
        }
    }
    cmd, env = _cli(tmp_path, data)
    log_path = Path(cfg.runs_dir) / "grasp" / "random" / "seed_0" / "log.json"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        _wait_for_episodes(proc, log_path, 2)
        os.kill(proc.pid, signal.SIGKILL)  # the parent only
        proc.wait()
        # every process of the group (worker, resource tracker) must be gone soon
        deadline = time.monotonic() + 30
        alive = True
        while alive and time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
                time.sleep(0.1)
            except ProcessLookupError:
                alive = False
        assert not alive, "a bench worker outlived its killed parent"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    killed = RunLog.load(log_path)
    assert 2 <= killed.n_episodes < 400
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    episodes = RunLog.load(log_path).column("episode")
    np.testing.assert_array_equal(episodes, np.arange(1, 401))
