"""Training-over-topics benchmark: trainer_node ingestion rate, update times inside the
node, and wall-clock training with 1 vs 2 workers.

Usage (repository root, after ``make build``)::

    .venv/bin/python benchmarks/bench_trainer.py [--quick] [--skip-workers] [--out benchmarks/results]

1. **Ingestion.** ``trainer_node`` (warm-up never reached: ingestion only) and
   test-side publishers (``tests/ros_training/rt_publisher.py``) as separate processes,
   publishing valid ``Transition`` messages as fast as they can: one worker x 50,000 and two
   workers x 25,000 in parallel. Reported: the trainer's rate from its first to its last
   accepted transition (``ingest_rate`` in ``/diagnostics``; goal >= 10,000/s), the CPU time
   of its subscription callbacks per message, the publishers' rates, and the counts
   (every transition received, none lost).
2. **Updates inside the node.** ``trainer_node`` with the hyper-parameters of
   ``config/trainer.yaml`` (warm-up shortened to 400 transitions) fed by an acting worker
   on the grasping env (``rt_actor``): the node's own timing of the LS²BR critic update
   (Eq. (19), both twins), of an update that also steps the actor (Eq. (22)), of the
   dictionary build (Algorithm 1) and of a checkpoint.
3. **Workers.** The same training budget (300 episodes in total) with 1 and with 2 acting
   workers (separate processes acting at 25 Hz, one asynchronous trainer with
   ``config/trainer.yaml`` as is): wall-clock for the budget, throughput, and the wall-clock
   until the stated learning success of ``tests/ros_training/test_learning.py``
   (``training_configs.first_approach``) is met, if it is.

Writes ``trainer.json`` and ``trainer.md``. Other jobs may share the two cores: the load
average is recorded, and wall-clock numbers are pessimistic.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: Control period of a benchmark worker [s]: 25 Hz, close to the simulator's real-time 24 Hz.
WORKER_STEP_DELAY = 0.04
KLSAC_RUN = ROOT / "bin" / "klsac-run"
HELPERS = ROOT / "tests" / "ros_training"


class Child:
    """A child process in its own process group, output to a log file."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], logs: Path) -> None:
        self.name = name
        self.log = logs / f"{name}.log"
        self._fh = open(self.log, "w")  # noqa: SIM115
        self.popen = subprocess.Popen(argv, env=env, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=self._fh,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    def output(self) -> str:
        self._fh.flush()
        return self.log.read_text(errors="replace")

    def wait_for(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output():
                return
            if self.popen.poll() is not None:
                break
            time.sleep(0.1)
        if text not in self.output():
            raise RuntimeError(f"{self.name}: {text!r} not seen; log {self.log}")

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self) -> None:
        for sig, t in ((signal.SIGINT, 15.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            try:
                os.killpg(self.popen.pid, sig)
                self.popen.wait(timeout=t)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        self._fh.close()


class Graph:
    """Children on one private ROS domain; ``close`` stops them all."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        shutil.rmtree(logs, ignore_errors=True)  # a fresh run: no checkpoint of an earlier one to resume
        logs.mkdir(parents=True)
        self.env = dict(os.environ)
        self.env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(201, 230))
        self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.env["PYTHONPATH"] = os.pathsep.join([str(HELPERS), self.env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.children: list[Child] = []

    def node(self, name: str, *ros_args: str) -> Child:
        return self._start(name, [str(KLSAC_RUN), "klsac_ros", "trainer_node", "--ros-args", *ros_args])

    def script(self, name: str, module: str, *args: str) -> Child:
        return self._start(name, [str(KLSAC_RUN), "-m", module, *args])

    def _start(self, name: str, argv: list[str]) -> Child:
        c = Child(name, argv, self.env, self.logs)
        self.children.append(c)
        return c

    def close(self) -> None:
        for c in reversed(self.children):
            c.stop()


def trainer_args(overrides: dict[str, Any], workers: tuple[str, ...], ckpt: Path | None = None) -> list[str]:
    args = ["-p", f"config_file:={ROOT / 'config' / 'trainer.yaml'}", "-p", f"overrides:='{json.dumps(overrides)}'",
            "-p", f"workers:=[{', '.join(workers)}]"]
    if ckpt is not None:
        args += ["-p", f"checkpoint_dir:={ckpt}"]
    return args


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def diag(mon: Path) -> dict[str, str]:
    d = read_json(mon)
    return d["diagnostics"] if d else {}


def wait_until(cond: Any, timeout: float, period: float = 0.2) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(period)
    return bool(cond())


def fnum(d: dict[str, str], key: str) -> float:
    try:
        return float(d[key])
    except (KeyError, ValueError):
        return math.nan


# ---------------------------------------------------------------------------------- 1
def bench_ingestion(tmp: Path, counts: list[int], repeats: int) -> list[dict[str, Any]]:
    out = []
    no_updates = {"klsac": {"agent": {"warmup_steps": 150000}, "buffer": {"capacity": 200000}},
                  "trainer": {"diagnostics_period": 0.2}}
    for rep in range(repeats):
        for layout in ([counts[0]], [counts[1], counts[1]]):
            workers = tuple(f"w{i}" for i in range(len(layout)))
            g = Graph(tmp / f"ingest_{len(layout)}_{rep}")
            try:
                tr = g.node("trainer", *trainer_args(no_updates, workers))
                tr.wait_for("trainer_node: run", 120)
                mon = g.logs / "monitor.json"
                g.script("monitor", "rt_monitor", "--out", str(mon))
                pubs = [g.script(f"pub_{w}", "rt_publisher", "--worker", w, "--count", str(n), "--seed", str(i),
                                 "--out", str(g.logs / f"pub_{w}.json")) for i, (w, n) in enumerate(zip(workers, layout))]
                for p in pubs:
                    p.wait(600)
                total = sum(layout)
                wait_until(lambda total=total, mon=mon: diag(mon).get("accepted") == str(total)
                           and diag(mon).get("transitions") == str(total), 120)
                time.sleep(0.6)
                d = diag(mon)
                pub_res = [read_json(g.logs / f"pub_{w}.json") for w in workers]
                out.append({
                    "workers": len(layout),
                    "published": total,
                    "received": int(fnum(d, "received")),
                    "accepted": int(fnum(d, "accepted")),
                    "stored": int(fnum(d, "transitions")),
                    "lost": int(fnum(d, "lost")),
                    "ingest_rate": fnum(d, "ingest_rate"),
                    "ingest_window_s": fnum(d, "ingest_window_s"),
                    "callback_us_per_msg": fnum(d, "ingest_us_per_msg"),
                    "publisher_rates": [r["publish_rate"] for r in pub_res if r],
                })
                print(f"ingestion {len(layout)} worker(s): {out[-1]['ingest_rate']:.0f}/s, "
                      f"{out[-1]['accepted']}/{total} accepted", flush=True)
            finally:
                g.close()
    return out


# ---------------------------------------------------------------------------------- 2, 3
def train_run(tmp: Path, name: str, n_workers: int, episodes: int, overrides: dict[str, Any],
              criterion: Any, step_delay: float, timeout: float) -> dict[str, Any]:
    """One async training run; ``criterion(history) -> episode | None`` (over the final
    checkpoint's episode history) dates the stated success via the diagnostics samples."""
    workers = tuple(f"w{i}" for i in range(n_workers))
    g = Graph(tmp / name)
    try:
        ckpt = g.logs / "ckpt"
        tr = g.node("trainer", *trainer_args(overrides, workers, ckpt))
        tr.wait_for("trainer_node: run", 120)
        mon = g.logs / "monitor.json"
        g.script("monitor", "rt_monitor", "--out", str(mon))
        t0 = time.monotonic()
        actors = [g.script(f"actor_{w}", "rt_actor", "--worker", w, "--episodes", str(episodes),
                           "--first-seed", str(100 * i), "--actor-seed", str(i), "--step-delay", str(step_delay),
                           "--out", str(g.logs / f"actor_{w}.json"), "--timeout", str(timeout))
                  for i, w in enumerate(workers)]
        samples = []
        while any(a.popen.poll() is None for a in actors) and time.monotonic() - t0 < timeout:
            time.sleep(0.5)
            d = diag(mon)
            if not d:
                continue
            samples.append({"t": time.monotonic() - t0, "episodes": fnum(d, "episodes"),
                            "return_mean": fnum(d, "return_mean")})
        wall = time.monotonic() - t0
        results = [read_json(g.logs / f"actor_{w}.json") for w in workers]
        sent = sum(r["sent"] for r in results if r)
        wait_until(lambda: diag(mon).get("transitions") == str(sent), 60)
        d = diag(mon)
        reached: dict[str, float] | None = None
        if criterion is not None:
            for sub in ("klsac_common", "klsac_core", "klsac_ros", "ur5_sim_bridge"):
                if str(ROOT / "src" / sub) not in sys.path:
                    sys.path.insert(0, str(ROOT / "src" / sub))
            from klsac_ros.training.resume import load_latest

            tr.stop()
            final = load_latest(ckpt)
            hit = criterion(final.state["episodes"]["history"]) if final is not None else None
            if hit is not None:
                t_hit = next((s["t"] for s in samples if s["episodes"] >= hit), wall)
                reached = {"seconds": t_hit, "episodes": float(hit)}
        return {
            "workers": n_workers,
            "episodes": int(fnum(d, "episodes")),
            "transitions": int(fnum(d, "transitions")),
            "sent": sent,
            "wall_s": wall,
            "transitions_per_s": sent / wall if wall else math.nan,
            "reached": reached,
            "final_return_mean": fnum(d, "return_mean"),
            "dictionary_size": int(fnum(d, "dictionary_size")),
            "critic_updates": int(fnum(d, "critic_updates")),
            "actor_updates": int(fnum(d, "actor_updates")),
            "updates_skipped": int(fnum(d, "updates_skipped")),
            "critic_update_ms_p50": fnum(d, "critic_update_ms_p50"),
            "critic_update_ms_mean": fnum(d, "critic_update_ms_mean"),
            "critic_actor_update_ms_p50": fnum(d, "actor_update_ms_p50"),
            "critic_actor_update_ms_mean": fnum(d, "actor_update_ms_mean"),
            "critic_solve_ms_p50": fnum(d, "critic_solve_ms_p50"),
            "critic_solve_ms_mean": fnum(d, "critic_solve_ms_mean"),
            "critic_solves": int(fnum(d, "critic_solves")),
            "buffer_size": int(fnum(d, "buffer_size")),
            "dictionary_build_s": fnum(d, "dictionary_build_s"),
            "versions_used": [len(r["versions_used"]) for r in results if r],
            "lost": int(fnum(d, "lost")),
            "rejected": int(fnum(d, "rejected")),
            "curve": samples[:: max(1, len(samples) // 60)],
        }
    finally:
        g.close()


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def write_report(res: dict[str, Any], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "trainer.json").write_text(json.dumps(res, indent=1))
    lines = [
        "# Training over topics benchmark (trainer_node)",
        "",
        f"Generated {res['generated']} by `benchmarks/bench_trainer.py{' --quick' if res['quick'] else ''}`.",
        "",
        "## Machine",
        "",
        f"- {res['machine']['cpu']}, {res['machine']['cores']} cores; {res['machine']['platform']}",
        f"- load average at start {res['load_start']}, at end {res['load_end']} (other jobs shared the cores; "
        "wall-clock numbers are pessimistic)",
        "",
        "## 1. Ingestion rate (trainer_node, separate publisher processes, reliable QoS, keep-last depth 100000)",
        "",
        "| workers | published | received | stored | lost | trainer ingest rate [1/s] | callback CPU [us/msg] "
        "| publisher rate(s) [1/s] | goal |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["ingestion"]:
        lines.append(
            f"| {r['workers']} | {r['published']} | {r['received']} | {r['stored']} | {r['lost']} | "
            f"{r['ingest_rate']:.0f} | {r['callback_us_per_msg']:.1f} | "
            f"{', '.join(f'{x:.0f}' for x in r['publisher_rates'])} | >= 10000 |"
        )
    lines += [
        "",
        "The trainer rate is measured from its first to its last accepted transition of the burst; "
        "the callback CPU time per message (parse, validate, sequence check, queue) bounds what one "
        "executor thread could take: 1e6 / (us per message) transitions per second. With two "
        "publishers, three busy Python processes (plus other jobs) share the two cores, so the "
        "two-worker rate is CPU-bound by the publishers, not by the trainer's callback.",
        "",
    ]
    upd = res.get("updates")
    if upd:
        lines += [
            "## 2. Update times inside the node (config/trainer.yaml hyper-parameters, warm-up 400)",
            "",
            f"{upd['transitions']} transitions ({upd['buffer_size']} in the buffer at the end), dictionary "
            f"{upd['dictionary_size']} atoms; {upd['critic_updates']} critic updates of which "
            f"{upd['critic_solves']} critic-only solves (critic.data: buffer solves Eq. (19) over the whole "
            f"buffer every buffer_solve_interval updates), {upd['actor_updates']} actor steps. The node times "
            "every update; the median of all critic-only updates is the bookkeeping between solves.",
            "",
            "| work | p50 [ms] | mean [ms] |",
            "|---|---|---|",
            f"| critic-only update (any) | {upd['critic_update_ms_p50']:.1f} | {upd['critic_update_ms_mean']:.1f} |",
            f"| LS2BR solve (Eq. (19), both twins, incl. next-action sampling) | "
            f"{upd['critic_solve_ms_p50']:.1f} | {upd['critic_solve_ms_mean']:.1f} |",
            f"| update with actor/temperature steps (Eqs. (20)-(22)) | {upd['critic_actor_update_ms_p50']:.1f} | "
            f"{upd['critic_actor_update_ms_mean']:.1f} |",
            f"| dictionary build at the end of warm-up (Algorithm 1) + first solve | "
            f"{upd['dictionary_build_s'] * 1e3:.0f} | |",
            "",
        ]
    wk = res.get("workers")
    if wk:
        lines += [
            "## 3. One vs two acting workers (async trainer)",
            "",
            f"{wk['episodes']} episodes in total, workers acting at {1 / wk['step_delay']:.0f} Hz (test-side acting "
            "loop `rt_actor`: the grasping env + the acting code of policy_node), trainer in async mode with "
            f"config/trainer.yaml as is (the recipe of config/klsac.yaml; above {wk['max_backlog']} waiting "
            "transitions it stores without updating, counted as skipped). "
            f"Success: {wk['criterion']}, over the episodes in the order the trainer received them; its "
            "wall-clock is the first diagnostics sample (every 0.5 s) that counts that many episodes.",
            "",
            "| workers | episodes | transitions | wall [s] | transitions/s | success reached | "
            "updates skipped | final mean return |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in wk["runs"]:
            reached = (f"{r['reached']['seconds']:.0f} s, {r['reached']['episodes']:.0f} episodes"
                       if r["reached"] else "not reached")
            lines.append(
                f"| {r['workers']} | {r['episodes']} | {r['transitions']} | {r['wall_s']:.0f} | "
                f"{r['transitions_per_s']:.0f} | {reached} | {r['updates_skipped']} | {r['final_return_mean']:.0f} |"
            )
        lines.append("")
    elif res.get("workers_note"):
        lines += ["## 3. One vs two acting workers", "", res["workers_note"], ""]
    (out / "trainer.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller bursts, shorter runs")
    ap.add_argument("--skip-workers", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--tmp", type=Path, default=Path("/tmp/bench_trainer"))
    args = ap.parse_args()
    args.tmp.mkdir(parents=True, exist_ok=True)
    try:
        cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                    if ln.startswith("model name")), platform.processor())
    except OSError:
        cpu = platform.processor()
    res: dict[str, Any] = {
        "generated": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "quick": args.quick,
        "machine": {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
                    "python": sys.version.split()[0]},
        "load_start": _load(),
    }
    counts = [10000, 5000] if args.quick else [50000, 25000]
    res["ingestion"] = bench_ingestion(args.tmp, counts, 1 if args.quick else 2)

    upd_cfg = {"klsac": {"agent": {"warmup_steps": 400}},
               "trainer": {"diagnostics_period": 0.5, "max_backlog": None}}
    res["updates"] = train_run(args.tmp, "updates", 1, 30 if args.quick else 50, upd_cfg, None, 0.0, 1800)
    print(f"updates: critic p50 {res['updates']['critic_update_ms_p50']:.1f} ms", flush=True)

    if args.skip_workers:
        res["workers_note"] = "Not measured in this run (--skip-workers)."
    else:
        from importlib import import_module

        sys.path.insert(0, str(HELPERS))
        learn = import_module("training_configs")
        wcfg = {"trainer": {"diagnostics_period": 0.5}}
        episodes = 100 if args.quick else 300
        runs = [train_run(args.tmp, f"workers_{n}", n, episodes // n, wcfg, learn.approach_from_history,
                          WORKER_STEP_DELAY, 3600) for n in (1, 2)]
        res["workers"] = {"criterion": learn.CRITERION_NOTE, "episodes": episodes, "max_backlog": 200,
                          "step_delay": WORKER_STEP_DELAY, "runs": runs}
    res["load_end"] = _load()
    write_report(res, args.out)
    print(f"wrote {args.out / 'trainer.md'}")


if __name__ == "__main__":
    main()
