"""Run the comparison: one resumable job per (task, algorithm, seed), in parallel.

* A job loads ``<run_dir>/log.json`` if present and restores the checkpoint it names, so
  an interrupted run continues from its last checkpoint and a finished one is skipped
  (raising ``episodes`` in the config extends finished runs from their final checkpoint).
* Jobs run in ``workers`` processes started with ``spawn`` (fresh interpreters: no forked
  torch/pybullet state), each with ``torch.set_num_threads(torch_threads)``; ``workers: 0``
  runs them in this process (tests, debugging). Longest jobs are started first.
* Workers report finished episodes through a queue to one ``tqdm`` bar.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from klsac_bench.config import AlgoSpec, BenchConfig, TaskSpec, TransferSpec
from klsac_bench.context import LOG_NAME, RunContext
from klsac_bench.episode_log import RunLog
from klsac_bench.errors import RunLogError

__all__ = ["Job", "JobResult", "plan_jobs", "run_all", "run_dir_for", "run_job"]


@dataclass(frozen=True)
class Job:
    """Everything a worker needs for one run (picklable)."""

    task: TaskSpec
    algo: AlgoSpec
    seed: int
    target_episodes: int
    episode_steps: int
    env_imports: tuple[str, ...]
    checkpoint_every: int
    torch_threads: int
    transfer: TransferSpec
    run_dir: str

    @property
    def key(self) -> str:
        return f"{self.task.name}/{self.algo.name}/seed_{self.seed}"

    def cost(self) -> float:
        """Rough relative cost, to start the longest jobs first."""
        if self.algo.is_reference:
            return 0.05 * self.target_episodes
        grad = float(self.algo.kwargs.get("gradient_steps", 1) or 1)
        base = 3.0 if self.algo.kind == "klsac" else 1.0
        return self.target_episodes * (base + grad)


@dataclass(frozen=True)
class JobResult:
    key: str
    ok: bool
    n_episodes: int
    env_steps: int
    wall_time: float
    skipped: bool = False
    error: str = ""


def run_dir_for(runs_dir: str | Path, task: str, algo: str, seed: int) -> Path:
    return Path(runs_dir) / task / algo / f"seed_{seed}"


def plan_jobs(cfg: BenchConfig, runs_dir: str | Path | None = None) -> list[Job]:
    """All runnable (task, algo, seed) jobs of ``cfg`` (placeholders are skipped)."""
    root = Path(runs_dir if runs_dir is not None else cfg.runs_dir)
    jobs = []
    for task in cfg.tasks:
        for algo in cfg.algorithms:
            if not algo.runnable:
                continue
            for seed in cfg.seeds:
                jobs.append(
                    Job(
                        task=task,
                        algo=algo,
                        seed=seed,
                        target_episodes=cfg.budget(algo),
                        episode_steps=cfg.episode_steps,
                        env_imports=tuple(cfg.env_imports),
                        checkpoint_every=cfg.checkpoint_every,
                        torch_threads=cfg.torch_threads,
                        transfer=cfg.transfer,
                        run_dir=str(run_dir_for(root, task.name, algo.name, seed)),
                    )
                )
    return jobs


def _load_or_new(job: Job) -> RunLog:
    path = Path(job.run_dir) / LOG_NAME
    if path.exists():
        log = RunLog.load(path)
        if (log.algo, log.task, log.seed) != (job.algo.name, job.task.name, job.seed):
            raise RunLogError(f"{path} belongs to another run ({log.algo}/{log.task}/{log.seed})")
        if log.checkpoint is None or not (Path(job.run_dir) / log.checkpoint).is_dir():
            log.episodes.clear()  # no usable checkpoint: start over
            log.checkpoint = None
            log.wall_time = 0.0
            log.evaluation = {}
        log.target_episodes = job.target_episodes
        return log
    return RunLog(job.algo.name, job.task.name, job.seed, job.target_episodes)


def job_is_complete(job: Job) -> bool:
    """True if the job's log is finished (and evaluated, when transfer is enabled)."""
    path = Path(job.run_dir) / LOG_NAME
    if not path.exists():
        return False
    try:
        log = RunLog.load(path)
    except RunLogError:
        return False
    if log.n_episodes < job.target_episodes or log.checkpoint is None:
        return False
    return not (job.transfer.enabled and not _evaluation_done(log, job))


def _evaluation_done(log: RunLog, job: Job) -> bool:
    ev = log.evaluation
    return bool(ev) and ev.get("n_episodes_trained") == log.n_episodes and \
        ev.get("episodes") == job.transfer.episodes and ev.get("source") == job.transfer.source


def run_job(
    job: Job,
    progress: Callable[[int], None] | None = None,
    crash_after: int | None = None,
) -> JobResult:
    """Run (or resume, or skip) one job in this process.

    Args:
        job: the job.
        progress: called with counts of newly finished episodes.
        crash_after: testing hook, see :class:`~klsac_bench.context.RunContext`.
    """
    import torch

    from klsac_bench.envs import import_env_modules, make_task_env
    from klsac_bench.registry import make_adapter

    torch.set_num_threads(job.torch_threads)
    import_env_modules(job.env_imports)
    run_dir = Path(job.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    log = _load_or_new(job)
    if log.finished and not (job.transfer.enabled and not _evaluation_done(log, job)):
        return JobResult(job.key, True, log.n_episodes, log.env_steps, log.wall_time, skipped=True)
    make_env = partial(make_task_env, job.task, job.episode_steps, job.env_imports)
    adapter = make_adapter(job.algo, make_env, job.seed, job.target_episodes * job.episode_steps)
    try:
        ctx = RunContext(log, run_dir, job.checkpoint_every, progress, crash_after)
        ckpt = ctx.checkpoint_dir()
        if ckpt is not None:
            adapter.load(ckpt, ctx)
        log.meta.update({"adapter": adapter.describe(), "episode_steps": job.episode_steps,
                         "env_id": job.task.env_id, "env_kwargs": job.task.kwargs})
        if not ctx.finished:
            adapter.learn(ctx)
            if ctx.checkpoint_due():  # adapters commit at the budget; be safe
                ctx.commit(adapter.save)
        if job.transfer.enabled and not _evaluation_done(log, job):
            from klsac_bench.transfer import evaluate_transfer

            log.evaluation = evaluate_transfer(adapter, make_env, job.transfer, job.seed)
            log.evaluation["n_episodes_trained"] = log.n_episodes
            ctx.save_log()
    finally:
        adapter.close()
    return JobResult(job.key, True, log.n_episodes, log.env_steps, log.wall_time)


# -- parallel execution --------------------------------------------------------------------

_QUEUE: Any = None
_PARENT_PID: int | None = None


def _init_worker(q: Any, parent_pid: int | None = None) -> None:
    global _QUEUE, _PARENT_PID
    _QUEUE = q
    _PARENT_PID = parent_pid


def _exit_if_orphaned() -> None:
    """End a worker whose ``bench run`` process is gone (``kill <pid>`` of the parent
    alone, or a scheduler killing it): left running it would keep writing its run
    directory, and a rerun would start a second writer on the same run. Called between
    episodes, where the log on disk always matches a complete checkpoint (the same state
    a SIGKILL leaves), so the next ``bench run`` resumes it cleanly."""
    if _PARENT_PID is not None and os.getppid() != _PARENT_PID:
        os._exit(3)


class _Batched:
    """Forward progress counts to the queue at most every ``period`` seconds."""

    def __init__(self, key: str, period: float = 0.5) -> None:
        self.key, self.period, self.pending, self.last = key, period, 0, time.monotonic()

    def __call__(self, n: int) -> None:
        _exit_if_orphaned()
        self.pending += n
        now = time.monotonic()
        if now - self.last >= self.period:
            self.flush()
            self.last = now

    def flush(self) -> None:
        if self.pending and _QUEUE is not None:
            _QUEUE.put((self.key, self.pending))
        self.pending = 0


def _worker(job: Job) -> JobResult:
    progress = _Batched(job.key)
    try:
        return run_job(job, progress)
    except Exception as err:  # reported, the other jobs go on
        return JobResult(job.key, False, 0, 0, 0.0, error=f"{err!r}\n{traceback.format_exc()}")
    finally:
        progress.flush()


def _remaining(job: Job) -> int:
    path = Path(job.run_dir) / LOG_NAME
    done = 0
    if path.exists():
        try:
            log = RunLog.load(path)
            done = log.n_episodes if log.checkpoint else 0
        except RunLogError:
            done = 0
    return max(0, job.target_episodes - done)


def run_all(
    cfg: BenchConfig,
    runs_dir: str | Path | None = None,
    only_tasks: Sequence[str] | None = None,
    only_algos: Sequence[str] | None = None,
    show_progress: bool = True,
) -> list[JobResult]:
    """Run every pending job of ``cfg``; returns one result per job (skipped ones too)."""
    from tqdm import tqdm

    jobs = [
        j for j in plan_jobs(cfg, runs_dir)
        if (not only_tasks or j.task.name in only_tasks)
        and (not only_algos or j.algo.name in only_algos)
    ]
    jobs.sort(key=lambda j: -j.cost())
    pending = [j for j in jobs if not job_is_complete(j)]
    results = [JobResult(j.key, True, j.target_episodes, 0, 0.0, skipped=True)
               for j in jobs if j not in pending]
    total = sum(_remaining(j) for j in pending)
    bar = tqdm(total=total, unit="ep", disable=not show_progress, dynamic_ncols=True,
               desc=f"{len(pending)} runs")
    try:
        if cfg.n_workers == 0:
            for j in pending:
                bar.set_postfix_str(j.key)
                results.append(_run_inline(j, bar))
            return results
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        workers = min(cfg.n_workers, max(1, len(pending)))
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(q, os.getpid())) as pool:
            futures: list[Future[JobResult]] = [pool.submit(_worker, j) for j in pending]
            while True:
                _drain(q, bar, timeout=0.2)
                if all(f.done() for f in futures):
                    break
            _drain(q, bar, timeout=0.2)
            results.extend(f.result() for f in futures)
    finally:
        bar.close()
    return results


def _run_inline(job: Job, bar: Any) -> JobResult:
    try:
        return run_job(job, bar.update)
    except Exception as err:
        return JobResult(job.key, False, 0, 0, 0.0, error=f"{err!r}\n{traceback.format_exc()}")


def _drain(q: Any, bar: Any, timeout: float) -> None:
    try:
        key, n = q.get(timeout=timeout)
        bar.update(n)
        bar.set_postfix_str(key)
        while True:
            key, n = q.get_nowait()
            bar.update(n)
    except queue_mod.Empty:
        return
