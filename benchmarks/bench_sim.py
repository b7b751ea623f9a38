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


Episode = tuple[int, np.ndarray]  # (reset seed, actions)


def time_steps(env: UR5GraspEnv, episodes: list[Episode]) -> tuple[float, float, int]:
    """(wall-clock steps/s, steps per CPU-second, steps) over ``episodes``, resets included.

    The CPU-time rate is what one dedicated core delivers; the wall-clock rate also counts
    the time other processes held the core.
    """
    steps = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            steps += 1
            if term or trunc:
                break
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return steps / wall, steps / cpu, steps


def expert_episodes(env: UR5GraspEnv, n_steps: int, seed: int) -> list[Episode]:
    """Record the expert's pick-and-place episodes (replayed with the same seeds for timing;
    the env is deterministic, so the replays grasp and release exactly like the originals)."""
    expert = ScriptedExpert(env.cfg, obstacles=env.obstacles)
    out: list[Episode] = []
    total = 0
    while total < n_steps:
        s = seed + len(out)
        obs, info = env.reset(seed=s)
        expert.reset()
        actions = []
        for _ in range(env.cfg.max_episode_steps):
            a = expert.act(obs, info)
            actions.append(a)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        out.append((s, np.asarray(actions, dtype=np.float32)))
        total += len(actions)
    return out


def bench_steps(obstacles: bool, n_steps: int, repeats: int) -> dict[str, Any]:
    env = UR5GraspEnv(obstacles=obstacles)
    rng = np.random.default_rng(0)
    n_ep = n_steps // env.cfg.max_episode_steps
    shape = (env.cfg.max_episode_steps, 6)
    workloads = {
        "random_actions": [(s, rng.uniform(-1.0, 1.0, shape).astype(np.float32)) for s in range(n_ep)],
        "expert_actions": expert_episodes(env, n_steps, seed=500),
        "zero_actions": [(s, np.zeros(shape, dtype=np.float32)) for s in range(n_ep)],
    }
    out: dict[str, Any] = {}
    for name, episodes in workloads.items():
        rates, cpu_rates, steps = [], [], 0
        for _ in range(repeats):
            rate, cpu_rate, steps = time_steps(env, episodes)
            rates.append(rate)
            cpu_rates.append(cpu_rate)
        out[name] = {"best": max(rates), "median": statistics.median(rates),
                     "cpu_best": max(cpu_rates), "cpu_median": statistics.median(cpu_rates),
                     "steps": steps, "episodes": len(episodes)}
    env.close()
    return out


def bench_render(n_frames: int) -> dict[str, Any]:
    env = UR5GraspEnv()
    env.reset(seed=0)
    out: dict[str, Any] = {}
    for w, h in ((640, 480), (320, 240)):
        env.render_rgbd(w, h)  # warm-up
        times, cpu = [], []
        for _ in range(n_frames):
            t0, c0 = time.perf_counter(), time.process_time()
            env.render_rgbd(w, h)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        out[f"{w}x{h}"] = {
            "median_ms": 1e3 * statistics.median(times),
            "min_ms": 1e3 * min(times),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
            "cpu_median_ms": 1e3 * statistics.median(cpu),
        }
    env.close()
    return out


def bench_expert(obstacles: bool, episodes: int, plan_obstacles: bool | None = None) -> dict[str, Any]:
    env = UR5GraspEnv(obstacles=obstacles)
    expert = ScriptedExpert(env.cfg, obstacles=obstacles if plan_obstacles is None else plan_obstacles)
    success, collision, first_success, first_grasp, returns, act_time, n_act = 0, 0, [], [], [], 0.0, 0
    for ep in range(episodes):
        obs, info = env.reset(seed=ep)
        expert.reset()
        ret, first, grasp = 0.0, None, None
        for k in range(env.cfg.max_episode_steps):
            t0 = time.perf_counter()
            a = expert.act(obs, info)
            act_time += time.perf_counter() - t0
            n_act += 1
            obs, r, term, trunc, info = env.step(a)
            ret += float(r)
            if info["success"] and first is None:
                first = k + 1
            if info["grasped"] and grasp is None:
                grasp = k + 1
            if term or trunc:
                break
        success += bool(info["success"])
        collision += bool(info["collision"])
        returns.append(ret)
        if info["success"] and first is not None:
            first_success.append(first)
        if grasp is not None:
            first_grasp.append(grasp)
    env.close()
    return {
        "episodes": episodes,
        "success_rate": success / episodes,
        "collision_rate": collision / episodes,
        "steps_to_first_success_mean": float(np.mean(first_success)) if first_success else None,
        "steps_to_first_success_max": int(max(first_success)) if first_success else None,
        "steps_to_grasp_mean": float(np.mean(first_grasp)) if first_grasp else None,
        "steps_to_grasp_max": int(max(first_grasp)) if first_grasp else None,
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
        "Actions are generated beforehand (expert episodes are recorded, then replayed with their "
        "seeds: they include the grasp and release physics); resets are included. "
        "`per CPU-s` = steps per second of this process's CPU time (what one dedicated core "
        "delivers); `wall` = steps per wall-clock second, lower when other jobs share the core. "
        f"Best and median of {res['repeats']} repeats.",
        "",
        "| task | actions | per CPU-s (best / median) | wall steps/s (best / median) | steps / episodes |",
        "|---|---|---|---|---|",
    ]
    for task_name, wl in res["steps_per_second"].items():
        for name, v in wl.items():
            lines.append(f"| {task_name} | {name} | {v['cpu_best']:.0f} / {v['cpu_median']:.0f} | "
                         f"{v['best']:.0f} / {v['median']:.0f} | {v['steps']} / {v['episodes']} |")
    lines += ["", "## RGB-D frame (colour + aligned 16-bit depth), `env.render_rgbd()`", "",
              "| resolution | CPU ms (median) | wall ms: median / min / p90 |", "|---|---|---|"]
    for k, v in res["render"].items():
        lines.append(f"| {k} | {v['cpu_median_ms']:.1f} | {v['median_ms']:.1f} / {v['min_ms']:.1f} / "
                     f"{v['p90_ms']:.1f} |")
    lines += ["", "## Scripted IK expert, seeds 0..N-1", "",
              "| task | episodes | success | collision | steps to grasp (mean / max) | steps to success (mean / max) | mean return | expert ms/act |",
              "|---|---|---|---|---|---|---|---|"]

    def mean_max(v: dict[str, Any], key: str) -> str:
        return f"{v[key + '_mean']:.1f} / {v[key + '_max']}" if v[key + "_mean"] is not None else "-"

    for k, v in res["expert"].items():
        lines.append(f"| {k} | {v['episodes']} | {100 * v['success_rate']:.0f} % | "
                     f"{100 * v['collision_rate']:.0f} % | {mean_max(v, 'steps_to_grasp')} | "
                     f"{mean_max(v, 'steps_to_first_success')} | {v['episode_return_mean']:.0f} | "
                     f"{v['expert_act_ms']:.2f} |")
    lines += ["", "`UR5GraspObstacles-v0 (naive plan)` runs the obstacle-free plan (5 cm lift) in the "
              "obstacle task: its collision rate shows that the obstacles block the direct path.", ""]
    lines += design_notes(res)
    return "\n".join(lines)


def design_notes(res: dict[str, Any]) -> list[str]:
    e1, e2 = res["expert"]["UR5Grasp-v0"], res["expert"]["UR5GraspObstacles-v0"]
    return [
        "## Parameter choices",
        "",
        "* **Max joint step 0.12 rad** per action unit: the expert grasps the cube after at most "
        f"{e1['steps_to_grasp_max']} steps (mean {e1['steps_to_grasp_mean']:.1f}) and has placed it after "
        f"at most {e1['steps_to_first_success_max']} (with obstacles {e2['steps_to_first_success_max']}) "
        "of the 20 steps, so a learner has room for detours. 0.12 rad per 41.7 ms control step is "
        "2.9 rad/s, under the UR5's pi rad/s (`EnvConfig` rejects faster settings).",
        "* **10 physics substeps at 240 Hz** per control step: pybullet's default time step (stable "
        "friction grasps) at about 2k steps/s for free arm motion; holding the cube (8-12 "
        "finger/table contacts) makes a physics step 2-3x as expensive, hence the lower rate of "
        "the expert episodes. Position targets are interpolated per substep (straight joint-space "
        "line); arm torques are 10x the URDF efforts so the joints end each step within 1e-3 rad "
        "of the command; 20 solver iterations (pybullet default 50) keep the grasp and 0.3 mm "
        "place accuracy at ~40 % less cost while holding.",
        "* **Grasp radius 2 cm** (= the reward's distance truncation, half the cube edge): closing "
        "anywhere within it (offsets up to 1.9 cm in x, y or z, gripper yaw up to 45 deg off) "
        "still yields a friction grasp that survives a 12 cm lift.",
        "* **Success tolerance 3 cm** (cube centre to target, 3-D), also the release distance: a "
        "held cube is stopped, then released at most 3 cm above its resting height and lands "
        "inside the target disc.",
        "",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=4000, help="steps per step-rate workload")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args(argv)

    res: dict[str, Any] = {"machine": machine(), "config": EnvConfig().to_dict(), "repeats": args.repeats}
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
