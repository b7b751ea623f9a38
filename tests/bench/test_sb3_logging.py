"""SB3 episode logging: termination vs time-limit truncation from ``infos``/``dones``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from klsac_bench.config import AlgoSpec, TaskSpec, TransferSpec
from klsac_bench.episode_log import RunLog
from klsac_bench.runner import Job, run_job

COUNTING_ID = "klsac_test/Counting-v0"


class CountingEnv(gym.Env):
    """Reward 1 per step; even episodes terminate after 3 steps ("collision"), odd ones
    run into the 5-step TimeLimit."""

    observation_space = gym.spaces.Box(-10.0, 10.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def __init__(self) -> None:
        self.episode = -1
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.t, self.episode % 2], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.t += 1
        terminated = self.episode % 2 == 0 and self.t == 3
        info = {"dist_object_gripper": 1.0 / self.t, "dist_object_target": 2.0,
                "success": bool(terminated), "grasped": False, "collision": bool(terminated)}
        return self._obs(), 1.0, terminated, False, info


if COUNTING_ID not in gym.registry:
    gym.register(COUNTING_ID, entry_point=CountingEnv)  # type: ignore[arg-type]


def test_callback_separates_termination_from_truncation(tmp_path: Path) -> None:
    job = Job(
        task=TaskSpec("count", COUNTING_ID),
        algo=AlgoSpec("sac", "sb3", sb3_class="SAC",
                      kwargs={"learning_starts": 10, "batch_size": 8}),
        seed=0, target_episodes=6, episode_steps=5, env_imports=(), checkpoint_every=2,
        torch_threads=1, transfer=TransferSpec(enabled=False), run_dir=str(tmp_path / "run"))
    result = run_job(job)
    assert result.ok and result.n_episodes == 6 and result.env_steps == 24
    log = RunLog.load(tmp_path / "run" / "log.json")
    assert log.column("length").tolist() == [3, 5, 3, 5, 3, 5]
    assert log.column("ret").tolist() == [3, 5, 3, 5, 3, 5]
    assert log.column("truncated").tolist() == [0, 1, 0, 1, 0, 1]
    assert log.column("collision").tolist() == [1, 0, 1, 0, 1, 0]
    assert log.column("success").tolist() == [1, 0, 1, 0, 1, 0]
    assert log.column("env_steps").tolist() == [3, 8, 11, 16, 19, 24]
    np.testing.assert_allclose(log.column("dist_object_gripper"), [1 / 3, 0.2] * 3)
    # the replay buffer of the final checkpoint: 24 transitions, terminal flags at the
    # termination steps, timeouts (no bootstrapping cut) at the truncation steps
    with np.load(tmp_path / "run" / log.checkpoint / "replay_buffer.npz") as buf:  # type: ignore[operator]
        dones = buf["dones"][:, 0]
        timeouts = buf["timeouts"][:, 0]
    assert dones.shape == (24,)
    ends = np.cumsum([3, 5, 3, 5, 3, 5]) - 1
    assert np.flatnonzero(dones).tolist() == ends.tolist()
    assert np.flatnonzero(timeouts).tolist() == ends[1::2].tolist()


def test_sb3_logger_writes_csv_and_tensorboard_per_launch(tmp_path: Path) -> None:
    """SB3's own logger (train/* losses) to CSV and TensorBoard, one folder per launch: a
    resumed run adds a folder and overwrites nothing."""
    import csv

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def job(target: int) -> Job:
        return Job(task=TaskSpec("count", COUNTING_ID),
                   algo=AlgoSpec("sac", "sb3", sb3_class="SAC", kwargs={"learning_starts": 10, "batch_size": 8}),
                   seed=0, target_episodes=target, episode_steps=5, env_imports=(), checkpoint_every=2,
                   torch_threads=1, transfer=TransferSpec(enabled=False), run_dir=str(tmp_path / "run"))

    assert run_job(job(6)).ok
    assert run_job(job(8)).ok  # resumes from the episode-6 checkpoint
    folders = sorted(p.name for p in (tmp_path / "run" / "sb3_log").iterdir())
    assert folders == ["from_episode_0000000", "from_episode_0000006"]
    first = tmp_path / "run" / "sb3_log" / folders[0]
    with open(first / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6  # one dump per episode
    losses = [float(r["train/actor_loss"]) for r in rows if r.get("train/actor_loss")]
    assert losses  # gradient steps ran after learning_starts
    (event_file,) = first.glob("events.out.tfevents.*")
    acc = EventAccumulator(str(event_file), size_guidance={"scalars": 0})
    acc.Reload()
    tb = [e.value for e in acc.Scalars("train/actor_loss")]
    np.testing.assert_allclose(tb, losses, rtol=1e-6)
