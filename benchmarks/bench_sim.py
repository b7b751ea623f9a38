"""Simulator benchmark: env steps/s, RGB-D render time, scripted-expert success rates.

Usage (from the repository root; takes a few minutes on one core)::

    .venv/bin/python benchmarks/bench_sim.py [--episodes 100] [--steps 4000] [--out benchmarks/results]

Writes ``sim.json`` (all numbers) and ``sim.md`` (table + machine description). Step rates
exclude the time spent choosing actions (actions are generated beforehand); the expert's
own IK time is reported separately.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import ur5_sim_bridge.envs  # noqa: F401
except ImportError:  # running from a source checkout without the package installed
    sys.path.insert(0, str(ROOT / "src" / "ur5_sim_bridge"))

import pybullet  # noqa: E402
from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert, UR5GraspEnv  # noqa: E402


def machine() -> dict[str, Any]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "logical_cores": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
        "os": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pybullet_api": pybullet.getAPIVersion(),
    }


def time_steps(env: UR5GraspEnv, actions: np.ndarray, seed: int) -> tuple[float, int]:
    """Steps/s of env.step over ``actions`` (resets on episode end, reset time included)."""
    env.reset(seed=seed)
    resets = 0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            resets += 1
    return len(actions) / (time.perf_counter() - t0), resets


def expert_actions(env: UR5GraspEnv, n_steps: int, seed: int) -> np.ndarray:
    """Record the expert's actions over consecutive episodes (replayed for timing)."""
    expert = ScriptedExpert(env.cfg, obstacles=env.obstacles)
    out: list[np.ndarray] = []
    ep = 0
    while len(out) < n_steps:
        obs, info = env.reset(seed=seed + ep)
        expert.reset()
        ep += 1
        for _ in range(env.cfg.max_episode_steps):
            a = expert.act(obs, info)
            out.append(a)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
    return np.asarray(out[:n_steps], dtype=np.float32)


def bench_steps(obstacles: bool, n_steps: int, repeats: int) -> dict[str, Any]:
    env = UR5GraspEnv(obstacles=obstacles)
    rng = np.random.default_rng(0)
    workloads = {
        "random_actions": rng.uniform(-1.0, 1.0, (n_steps, 6)).astype(np.float32),
        "expert_actions": expert_actions(env, n_steps, seed=500),
        "zero_actions": np.zeros((n_steps, 6), dtype=np.float32),
    }
    out: dict[str, Any] = {}
    for name, actions in workloads.items():
        rates, resets = [], 0
        for r in range(repeats):
            rate, resets = time_steps(env, actions, seed=r)
            rates.append(rate)
        out[name] = {"best": max(rates), "median": statistics.median(rates), "resets": resets}
    env.close()
    return out


def bench_render(n_frames: int) -> dict[str, Any]:
    env = UR5GraspEnv()
    env.reset(seed=0)
    out: dict[str, Any] = {}
    for w, h in ((640, 480), (320, 240)):
        env.render_rgbd(w, h)  # warm-up
        times = []
        for _ in range(n_frames):
            t0 = time.perf_counter()
            env.render_rgbd(w, h)
            times.append(time.perf_counter() - t0)
        out[f"{w}x{h}"] = {
            "median_ms": 1e3 * statistics.median(times),
            "min_ms": 1e3 * min(times),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
        }
    env.close()
    return out


def bench_expert(obstacles: bool, episodes: int, plan_obstacles: bool | None = None) -> dict[str, Any]:
    env = UR5GraspEnv(obstacles=obstacles)
    expert = ScriptedExpert(env.cfg, obstacles=obstacles if plan_obstacles is None else plan_obstacles)
    success, collision, first_success, returns, act_time, n_act = 0, 0, [], [], 0.0, 0
    for ep in range(episodes):
        obs, info = env.reset(seed=ep)
        expert.reset()
        ret, first = 0.0, None
        for k in range(env.cfg.max_episode_steps):
            t0 = time.perf_counter()
            a = expert.act(obs, info)
            act_time += time.perf_counter() - t0
            n_act += 1
            obs, r, term, trunc, info = env.step(a)
            ret += float(r)
            if info["success"] and first is None:
                first = k + 1
            if term or trunc:
                break
        success += bool(info["success"])
        collision += bool(info["collision"])
        returns.append(ret)
        if info["success"] and first is not None:
            first_success.append(first)
    env.close()
    return {
        "episodes": episodes,
        "success_rate": success / episodes,
        "collision_rate": collision / episodes,
        "steps_to_first_success_mean": float(np.mean(first_success)) if first_success else None,
        "steps_to_first_success_max": int(max(first_success)) if first_success else None,
        "episode_return_mean": float(np.mean(returns)),
        "expert_act_ms": 1e3 * act_time / max(n_act, 1),
    }


def markdown(res: dict[str, Any]) -> str:
    m = res["machine"]
    cfg = res["config"]
    lines = [
        "# Simulator benchmark (`benchmarks/bench_sim.py`)",
        "",
        f"Machine: {m['cpu']}, {m['logical_cores']} logical cores (shared with other jobs; "
        f"load average {m['load_average_start'][0]:.2f} at start, {res['load_average_end'][0]:.2f} at end), "
        f"{m['os']}, Python {m['python']}, numpy {m['numpy']}, pybullet API {m['pybullet_api']}. "
        "Single process, pybullet DIRECT, TinyRenderer.",
        "",
        f"Control step = {cfg['substeps']} physics steps of {cfg['physics_time_step']:.5f} s "
        f"({1e3 * cfg['substeps'] * cfg['physics_time_step']:.1f} ms), max joint step "
        f"{cfg['max_joint_step']} rad, grasp radius {cfg['grasp_radius']} m, success tolerance "
        f"{cfg['success_tolerance']} m.",
        "",
        "## Env steps per second (no rendering, one core)",
        "",
        "Actions are generated beforehand; resets (on collision / after 20 steps) are included. "
        "`best` of the repeats is the figure least disturbed by other processes.",
        "",
        "| task | actions | best steps/s | median steps/s | resets |",
        "|---|---|---|---|---|",
    ]
    for task_name, wl in res["steps_per_second"].items():
        for name, v in wl.items():
            lines.append(f"| {task_name} | {name} | {v['best']:.0f} | {v['median']:.0f} | {v['resets']} |")
    lines += ["", "## RGB-D frame (colour + aligned 16-bit depth), `env.render_rgbd()`", "",
              "| resolution | median ms | min ms | p90 ms |", "|---|---|---|---|"]
    for k, v in res["render"].items():
        lines.append(f"| {k} | {v['median_ms']:.1f} | {v['min_ms']:.1f} | {v['p90_ms']:.1f} |")
    lines += ["", "## Scripted IK expert, seeds 0..N-1", "",
              "| task | episodes | success | collision | mean / max steps to success | mean return | expert ms/act |",
              "|---|---|---|---|---|---|---|"]
    for k, v in res["expert"].items():
        steps = (f"{v['steps_to_first_success_mean']:.1f} / {v['steps_to_first_success_max']}"
                 if v["steps_to_first_success_mean"] is not None else "-")
        lines.append(f"| {k} | {v['episodes']} | {100 * v['success_rate']:.0f} % | "
                     f"{100 * v['collision_rate']:.0f} % | {steps} | {v['episode_return_mean']:.0f} | "
                     f"{v['expert_act_ms']:.2f} |")
    lines += ["", "`UR5GraspObstacles-v0 (naive plan)` runs the obstacle-free plan (5 cm lift) in the "
              "obstacle task: its collision rate shows that the obstacles block the direct path.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=4000, help="steps per step-rate workload")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args(argv)

    res: dict[str, Any] = {"machine": machine(), "config": EnvConfig().to_dict()}
    res["steps_per_second"] = {
        "UR5Grasp-v0": bench_steps(False, args.steps, args.repeats),
        "UR5GraspObstacles-v0": bench_steps(True, args.steps, args.repeats),
    }
    res["render"] = bench_render(args.frames)
    res["expert"] = {
        "UR5Grasp-v0": bench_expert(False, args.episodes),
        "UR5GraspObstacles-v0": bench_expert(True, args.episodes),
        "UR5GraspObstacles-v0 (naive plan)": bench_expert(True, args.episodes, plan_obstacles=False),
    }
    res["load_average_end"] = list(os.getloadavg())
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim.json").write_text(json.dumps(res, indent=2) + "\n")
    (args.out / "sim.md").write_text(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
