"""Does KLSAC learn on klsac/UR5Grasp-v0? In-process training with a config file, several seeds.

Writes ``benchmarks/results/learning_recipe.json`` and ``learning_recipe.md``.

Run::

    .venv/bin/python benchmarks/learning_recipe.py [--config config/klsac_nodemo.yaml] [--seeds 0,1,2,3,4]
        [--episodes 300] [--workers 2] [--set critic.gamma=0.99 ...] [--out benchmarks/results/learning_recipe]

Each seed trains ``klsac_core.training.train`` (agent seed = reset seed = the seed) on the
default grasp env. Reported per seed: the first 25-episode window that meets the stated
learning success of ``tests/ros_training/test_learning.py`` (``training_configs.
first_approach``: mean final gripper-cube distance <= 0.22 m with <= 25 % table contacts),
the untrained first 50 episodes and the last 25 (final distance, collision share, return),
and how many episodes grasped the cube or placed it at the target.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests" / "ros_training"))

from bench_io import machine, write_results  # noqa: E402
from training_configs import CRITERION_NOTE, first_approach  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def _config(config: str, sets: list[str]) -> Any:
    """The YAML's KLSACConfig with ``SECTION.KEY=VALUE`` overrides (values parsed as YAML)."""
    import yaml

    from klsac_core.config import config_from_dict, config_to_dict, load_config

    d = config_to_dict(load_config(ROOT / config))
    for item in sets:
        key, sep, value = item.partition("=")
        section, dot, name = key.partition(".")
        if not sep or not dot or section not in d:
            raise ValueError(f"--set: expected SECTION.KEY=VALUE with a config section, got {item!r}")
        d[section][name] = yaml.safe_load(value)
    return config_from_dict(d)


def run_seed(config: str, seed: int, episodes: int, sets: list[str], obstacles: bool = False) -> dict[str, Any]:
    import gymnasium as gym
    import torch

    from klsac_core.agent import KLSAC
    from klsac_core.training import train
    from ur5_sim_bridge.envs import UR5GraspEnv

    torch.set_num_threads(1)

    class GraspCount(gym.Wrapper):
        grasped = False

        def reset(self, **kw: Any) -> Any:
            self.grasped = False
            return self.env.reset(**kw)

        def step(self, action: Any) -> Any:
            out = self.env.step(action)
            self.grasped = self.grasped or bool(out[4].get("grasped"))
            return out

    env = GraspCount(UR5GraspEnv(obstacles=obstacles))
    agent = KLSAC(env.observation_space, env.action_space, _config(config, sets), seed=seed)
    grasped: list[bool] = []
    t0 = time.perf_counter()
    stats = train(env, agent, episodes, callback=lambda _s: grasped.append(env.grasped), seed=seed)
    wall = time.perf_counter() - t0
    env.close()
    d = np.array([s.final_distances["dist_object_gripper"] for s in stats])
    c = np.array([s.terminated and not s.success for s in stats])
    r = np.array([s.episode_return for s in stats])

    def window(sl: slice) -> dict[str, float]:
        return {"distance": float(d[sl].mean()), "collisions": float(c[sl].mean()), "return": float(r[sl].mean())}

    return {"seed": seed, "episodes": episodes, "first_approach": first_approach(d, c),
            "untrained_first50": window(slice(0, 50)), "last25": window(slice(-25, None)),
            "best25_distance": float(min(d[i:i + 25].mean() for i in range(episodes - 24))),
            "grasped_episodes": int(sum(grasped)), "placed_episodes": int(sum(bool(s.success) for s in stats)),
            "atoms": len(agent.dictionary), "actor_updates": agent.actor_updates, "wall_s": wall,
            "curve_distance_25": [float(d[i:i + 25].mean()) for i in range(0, episodes, 25)],
            "curve_collisions_25": [float(c[i:i + 25].mean()) for i in range(0, episodes, 25)]}


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    lines = [
        f"# KLSAC learning on {res.get('env', 'klsac/UR5Grasp-v0')} with `{res['config']}`"
        + (f" and {', '.join(f'`{x}`' for x in res['set'])}" if res["set"] else "") + " (in process)",
        "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, "
        f"numpy {m['numpy']}; {m['date']}.",
        "",
        f"Stated success: {CRITERION_NOTE}; the column gives the episode that completes the first such "
        "window. Collisions: episodes ended by a table contact. Grasped / placed: episodes in which the "
        "gripper held the cube / the cube reached the target. With obstacles, collisions include "
        "obstacle contacts (-e3 each, Eq. (27)).",
        "",
        "| seed | success at episode | untrained (first 50): d, collisions, return | last 25: d, collisions, "
        "return | best 25-episode d | grasped | placed | atoms | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["runs"]:
        u, last = r["untrained_first50"], r["last25"]
        lines.append(
            f"| {r['seed']} | {r['first_approach'] or 'not met'} | {u['distance']:.3f} m, {u['collisions']:.2f}, "
            f"{u['return']:.0f} | {last['distance']:.3f} m, {last['collisions']:.2f}, {last['return']:.0f} | "
            f"{r['best25_distance']:.3f} m | {r['grasped_episodes']} | {r['placed_episodes']} | {r['atoms']} | "
            f"{r['wall_s']:.0f} |")
    lines += ["", "Final distance per 25-episode block (m), then collision share:", ""]
    for r in res["runs"]:
        lines.append(f"- seed {r['seed']}: " + " ".join(f"{x:.2f}" for x in r["curve_distance_25"]))
        lines.append("  collisions: " + " ".join(f"{x:.2f}" for x in r["curve_collisions_25"]))
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="config/klsac_nodemo.yaml",
                   help="YAML with a 'klsac' key, relative to the repo (default: the approach recipe, no demonstrations)")
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--obstacles", action="store_true", help="klsac/UR5GraspObstacles-v0 (21-D, Eq. (27))")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value, e.g. critic.gamma=0.99 (repeatable)")
    p.add_argument("--out", type=Path, default=RESULTS / "learning_recipe")
    args = p.parse_args()
    if args.episodes < 50:
        p.error("--episodes: must be >= 50 (the untrained window)")
    if not (ROOT / args.config).is_file():
        p.error(f"--config: no such file {ROOT / args.config}")
    seeds = [int(s) for s in args.seeds.split(",")]
    try:
        _config(args.config, args.set)
    except ValueError as err:
        p.error(str(err))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        runs = list(pool.map(run_seed, [args.config] * len(seeds), seeds, [args.episodes] * len(seeds),
                             [args.set] * len(seeds), [args.obstacles] * len(seeds)))
    env_id = "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0"
    res = {"config": args.config, "set": args.set, "env": env_id, "runs": runs, "machine": machine(),
           "command": " ".join([".venv/bin/python benchmarks/learning_recipe.py", *sys.argv[1:]])}
    write_results(args.out, res, render(res))
    for r in runs:
        print(f"seed {r['seed']}: success at {r['first_approach']}, last25 {r['last25']}", flush=True)
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
