"""The KLSAC demo: the simulator stands in for the UR5 and the D435i.

``bin/klsac-run klsac_ros demo`` (or, inside that environment,
``python -m klsac_ros.demo``):

1. uses the policy ``--checkpoint`` (default: the shipped trained policy,
   ``models/ur5_grasp`` or with ``--obstacles`` ``models/ur5_grasp_obstacles``); with
   ``--retrain`` (or when that folder is missing) it trains one in-process first with
   ``klsac_core`` and the default config (``KLSAC`` + ``training.train``: scripted-expert
   demonstrations, then KLSAC episodes; progress bar) into ``runs/demo/checkpoint``;
2. brings up ``sim_node``, ``object_localizer`` and ``policy_node`` as separate processes
   (profile ``sim`` of klsac_ros's ``config/nodes.yaml``: lock-step, perception in the
   loop) through the same supervisor as ``klsac_ros bringup``;
3. runs ``--episodes`` evaluation episodes over topics (reset service with seeds
   ``--seed``, ``--seed + 1``, ...), and the same seeds in-process with the ground-truth
   object pose for reference; with ``--randomize cell`` sim_node perturbs every episode
   (issue 17: physics, latency, joint calibration offset, drawn from the reset seed) and the
   in-process reference runs in the same worlds, so the gap between the two is what the
   perception on rendered frames costs;
4. prints a summary (grasp and place success, mean final distances, per-step policy
   latency), writes ``<out>/summary.json`` and a picture of one trajectory,
   ``<out>/trajectory.png``. The nodes' logs are in ``<out>/logs/``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from klsac_ros.bringup import Supervisor, default_config_path, repo_root
from klsac_ros.evaluation import EpisodeResult, EpisodeRunner, summarize
from klsac_ros.nodes_config import load_profile, profile_nodes

__all__ = ["evaluate_in_process", "main", "plot_trajectory", "train_checkpoint"]


def _single_threaded() -> None:
    """One torch and one OpenBLAS thread: on 2 shared cores a multi-threaded small
    ``numpy.linalg.solve`` (the LS2BR critic solve) is ~10x slower than a single thread."""
    import torch

    torch.set_num_threads(1)
    try:
        from klsac_ros.training.threads import limit_blas_threads
    except ImportError:  # pragma: no cover - the helper is optional
        return
    limit_blas_threads(1)


def is_checkpoint(path: Path) -> bool:
    """True if ``path`` holds a klsac_core policy checkpoint."""
    from klsac_core.policy import POLICY_FILE

    return (path / POLICY_FILE).is_file()


def train_checkpoint(
    path: Path,
    episodes: int,
    seed: int,
    obstacles: bool = False,
    klsac_config: Path | None = None,
    env_config: Path | None = None,
    progress: bool = True,
    max_seconds: float = math.inf,
) -> dict[str, Any]:
    """Train KLSAC in-process on the gymnasium env and save the agent checkpoint at ``path``.

    Stops early (after a whole episode) once ``max_seconds`` have passed.
    """
    from tqdm import tqdm

    from klsac_core.agent import KLSAC
    from klsac_core.config import load_config
    from klsac_core.training import train
    from ur5_sim_bridge.envs import UR5GraspEnv, make_demonstrator

    _single_threaded()
    env = UR5GraspEnv(str(env_config) if env_config else None, obstacles=obstacles)
    cfg = load_config(klsac_config) if klsac_config and klsac_config.is_file() else None
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=seed)
    bar = tqdm(total=episodes, desc="training KLSAC", unit="ep", file=sys.stdout, disable=not progress)
    recent: list[float] = []
    t0 = time.monotonic()

    def on_episode(st: Any) -> bool:
        recent.append(1.0 if st.success else 0.0)
        del recent[:-20]
        bar.set_postfix(ret=f"{st.episode_return:.0f}", success20=f"{np.mean(recent):.2f}", atoms=st.dictionary_size)
        bar.update(1)
        return time.monotonic() - t0 < max_seconds

    if agent.config.agent.demo_episodes:
        print(f"demonstrations: {agent.config.agent.demo_episodes} scripted-expert episodes, then "
              f"{agent.config.actor.bc_pretrain_steps} behaviour-cloning steps", flush=True)
    try:
        stats = train(env, agent, episodes, callback=on_episode, seed=seed, demonstrator=make_demonstrator(env))
    finally:
        bar.close()
        env.close()
    agent.save(path)
    return {
        "episodes": len(stats),
        "demo_episodes": agent.demo_episodes,
        "requested_episodes": episodes,
        "seed": seed,
        "seconds": time.monotonic() - t0,
        "time_limited": len(stats) < episodes,
        "success_last_20": float(np.mean(recent)) if recent else math.nan,
        "checkpoint": str(path),
    }


def evaluate_in_process(
    checkpoint: Path, seeds: Sequence[int], obstacles: bool = False, env_config: Path | None = None,
    randomization: Any = None,
) -> list[dict[str, Any]]:
    """Run the checkpoint's actor in-process (ground truth) on ``seeds`` with
    ``klsac_core.training.evaluate``; one dict per episode. ``randomization`` (a
    ``RandomizationConfig``): the episodes in the worlds ``sim_node`` draws for those seeds."""
    import torch

    from klsac_core.policy import ActorPolicy
    from klsac_core.training import evaluate
    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    torch.set_num_threads(1)
    policy = ActorPolicy.from_checkpoint(checkpoint)
    base = UR5GraspEnv(str(env_config) if env_config else None, obstacles=obstacles)
    env: Any = RandomizedEnv(base, randomization) if randomization is not None and randomization.enabled else base
    out = []
    try:
        for s in seeds:
            (st,) = evaluate(env, policy, 1, seed=int(s))
            out.append(
                {
                    "seed": int(s),
                    "success": bool(st.success),
                    "final_success": bool(st.final_distances.get("dist_object_target", math.inf)
                                          <= base.cfg.success_tolerance),
                    "length": st.length,
                    "terminated": bool(st.terminated),  # before the horizon: a collision unless terminate_on_success
                    "episode_return": st.episode_return,
                    "final_gripper_object_distance": st.final_distances.get("dist_object_gripper", math.nan),
                    "final_object_target_distance": st.final_distances.get("dist_object_target", math.nan),
                }
            )
    finally:
        env.close()
    return out


def fixed_extrinsic_overrides(env_config: Path | None = None,
                              node: str = "object_localizer") -> list[tuple[str, str, Any]]:
    """``object_localizer`` on the simulated camera's true extrinsic (``calibration_mode:
    fixed``), for randomised worlds: the calibration marker lies on the table, so a
    perturbed table height would shift a marker calibration; a cell's hand-eye calibration
    is done once, on the real table."""
    from klsac_common.geometry import transform_to_pose
    from ur5_sim_bridge.envs.camera import look_at
    from ur5_sim_bridge.envs.config import EnvConfig, load_env_config

    cfg = load_env_config(str(env_config)) if env_config else EnvConfig()
    pose = transform_to_pose(look_at(cfg.camera_eye, cfg.camera_target, cfg.camera_up))
    return [(node, "calibration_mode", "fixed"), (node, "camera_extrinsic", [float(v) for v in pose])]


def plot_trajectory(result: EpisodeResult, path: Path, title: str = "") -> Path:
    """Top view and height profile of one episode's gripper and object paths (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = np.asarray(result.gripper_path, dtype=float).reshape(-1, 3)
    b = np.asarray(result.object_path, dtype=float).reshape(-1, 3)
    pb = np.asarray(result.perceived_path, dtype=float).reshape(-1, 3)
    y = np.asarray(result.target, dtype=float).reshape(-1)
    fig, (ax_top, ax_z) = plt.subplots(1, 2, figsize=(11, 4.8))
    if len(g):
        ax_top.plot(g[:, 0], g[:, 1], "o-", color="tab:red", ms=3, label="gripper centre g")
        ax_top.plot(g[0, 0], g[0, 1], "o", color="tab:blue", ms=9, label="start")
        ax_z.plot(np.arange(len(g)), g[:, 2], "o-", color="tab:red", ms=3, label="gripper z")
    if len(b):
        ax_top.plot(b[:, 0], b[:, 1], "s-", color="tab:brown", ms=3, alpha=0.7, label="object b (ground truth)")
        ax_top.plot(b[0, 0], b[0, 1], "s", color="tab:brown", ms=10, mfc="none", label="Target-1 (object)")
        ax_z.plot(np.arange(len(b)), b[:, 2], "s-", color="tab:brown", ms=3, label="object z (ground truth)")
    if len(pb):
        ax_top.plot(pb[:, 0], pb[:, 1], "x", color="black", ms=5, label="object (perception)")
    if y.size == 3:
        ax_top.plot(y[0], y[1], "*", color="tab:green", ms=16, label="Target-2 (place)")
        ax_z.axhline(y[2], color="tab:green", ls="--", label="target z")
    ax_top.set_xlabel("x [m] (base_link)")
    ax_top.set_ylabel("y [m]")
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.grid(alpha=0.3)
    ax_top.legend(fontsize=7, loc="best")
    ax_top.set_title("top view")
    ax_z.set_xlabel("control step")
    ax_z.set_ylabel("z [m]")
    ax_z.grid(alpha=0.3)
    ax_z.legend(fontsize=7)
    ax_z.set_title("height")
    outcome = "placed" if result.success else ("grasped" if result.grasped else "missed")
    fig.suptitle(title or f"seed {result.seed}: {outcome}, {result.length} steps")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="klsac_ros demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="policy to run (default: the shipped <repo>/models/ur5_grasp[_obstacles])")
    parser.add_argument("--retrain", action="store_true",
                        help="train a policy with the default config into <out>/checkpoint and run it")
    parser.add_argument("--train-episodes", type=int, default=250,
                        help="KLSAC episodes after the demonstrations when training")
    parser.add_argument("--train-minutes", type=float, default=9.0, help="stop training after this long")
    parser.add_argument("--train-seed", type=int, default=0)
    parser.add_argument("--klsac-config", type=Path, default=None, help="default <repo>/config/klsac.yaml if present")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes over topics")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first evaluation episode")
    parser.add_argument("--profile", default="sim", help="nodes.yaml profile (sim, sim_ground_truth, ...)")
    parser.add_argument("--config", type=Path, default=None, help="nodes YAML (default: klsac_ros's config/nodes.yaml)")
    parser.add_argument("--obstacles", action="store_true", help="obstacle task (21-D state)")
    parser.add_argument("--env-config", type=Path, default=None, help="ur5_sim_bridge EnvConfig YAML")
    parser.add_argument("--randomize", default="",
                        help="domain randomisation of sim_node (none, cell, or a YAML file with a 'randomization:' "
                             "mapping); the in-process reference runs in the same worlds with the true cube position")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default <repo>/runs/demo)")
    parser.add_argument("--step-timeout", type=float, default=15.0, help="episode stalls after this long idle [s]")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("-o", "--override", action="append", default=[], metavar="NODE.PARAM:=VALUE")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``klsac_ros demo``; exit 0 if every episode ran (whatever its outcome)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from klsac_ros.nodes_config import parse_override

    args = build_parser().parse_args(argv)
    t_start = time.monotonic()
    root = repo_root()
    out = (args.out or root / "runs" / "demo").resolve()
    out.mkdir(parents=True, exist_ok=True)
    shipped = root / "models" / ("ur5_grasp_obstacles" if args.obstacles else "ur5_grasp")
    if args.retrain:
        checkpoint = (args.checkpoint or out / "checkpoint").resolve()
    else:
        checkpoint = (args.checkpoint or (shipped if is_checkpoint(shipped) else out / "checkpoint")).resolve()
    klsac_config = args.klsac_config or (root / "config" / "klsac.yaml")
    report: dict[str, Any] = {"profile": args.profile, "checkpoint": str(checkpoint)}
    provenance = checkpoint / "provenance.json"
    if not args.retrain and provenance.is_file():
        report["provenance"] = json.loads(provenance.read_text(encoding="utf-8"))
        print(f"policy {checkpoint} (shipped; provenance.json: {report['provenance'].get('summary', '')})",
              flush=True)

    if args.retrain or not is_checkpoint(checkpoint):
        print(f"training a policy into {checkpoint} ({args.train_episodes} episodes after the demonstrations)",
              flush=True)
        report["training"] = train_checkpoint(
            checkpoint, args.train_episodes, args.train_seed, args.obstacles, klsac_config, args.env_config,
            max_seconds=60.0 * args.train_minutes,
        )
        t = report["training"]
        print(f"trained {t['episodes']} episodes in {t['seconds']:.0f} s -> {checkpoint}", flush=True)
    # the model's state contract (issue 17): the sim, the node and the in-process reference
    # run it in the world it was trained in
    from klsac_ros.model_env import model_env_config, write_env_config
    from ur5_sim_bridge.envs.config import EnvConfig, load_env_config

    given = load_env_config(str(args.env_config)) if args.env_config else EnvConfig()
    try:
        env_cfg = model_env_config(checkpoint, given, given="--env-config")
    except ValueError as err:
        print(f"demo: {err}", file=sys.stderr)
        return 2
    if env_cfg != given:
        args.env_config = write_env_config(env_cfg, out / "env_config.yaml")
        print(f"env from the model's provenance -> {args.env_config}", flush=True)
    if env_cfg.observe_camera_gripper and args.profile == "sim":
        # the state's gripper centre is the camera's: the graph localises the gripper's marker too
        args.profile = "sim_camera_gripper"
        print("the model observes the gripper through the camera -> profile sim_camera_gripper", flush=True)
        report["profile"] = args.profile
    seeds = [args.seed + i for i in range(args.episodes)]
    from ur5_sim_bridge.envs.randomization import PRESETS, load_randomization

    randomize = args.randomize
    if randomize and randomize not in PRESETS:
        randomize = str(Path(randomize).resolve())
    try:
        rnd = load_randomization(randomize)
    except ValueError as err:
        print(f"demo: --randomize: {err}", file=sys.stderr)
        return 2
    if rnd.enabled:
        report["randomization"] = {"spec": args.randomize, "sim_node": rnd.without_object_observation().to_dict()}
    # the same worlds, the cube observed where it is (sim_node applies the camera pose error
    # to its rendering; the cube-position noise and bias are left to the perception)
    reference = evaluate_in_process(checkpoint, seeds, args.obstacles, args.env_config, rnd.true_cube())
    report["in_process"] = reference

    overrides: list[tuple[str, str, Any]] = [("policy_node", "checkpoint", str(checkpoint))]
    if args.obstacles:
        overrides.append(("sim_node", "obstacles", True))
    if args.env_config:
        overrides += [("sim_node", "env_config", str(args.env_config)), ("policy_node", "env_config", str(args.env_config))]
    if rnd.enabled:
        overrides.append(("sim_node", "randomization", randomize))
        graph = profile_nodes(args.config or default_config_path(), args.profile)
        for localizer in ("object_localizer", "gripper_localizer"):
            if localizer in graph:
                overrides += fixed_extrinsic_overrides(args.env_config, localizer)
    overrides += [parse_override(o) for o in args.override]
    profile = load_profile(args.config or default_config_path(), args.profile, overrides)
    keys = [n.key for n in profile.nodes]
    print(f"bringing up {', '.join(keys)} (profile {args.profile}); logs in {out / 'logs'}", flush=True)

    results: list[EpisodeResult] = []
    rclpy.init()
    runner = EpisodeRunner()
    executor = SingleThreadedExecutor()
    executor.add_node(runner)
    sup = Supervisor(profile, output=None, log_dir=out / "logs")
    t_eval = math.nan
    try:
        sup.start()
        runner.wait_ready(executor, timeout=120.0, need_camera="object_localizer" in keys)
        t0 = time.monotonic()
        for s in seeds:
            dead = sup.exited()
            if dead:
                raise RuntimeError(f"{dead[0].spec.key} exited with code {dead[0].returncode}")
            res = runner.run_episode(s, executor, step_timeout=args.step_timeout)
            results.append(res)
            print(
                f"  episode seed {s}: {res.length} steps, grasped {res.grasped}, placed {res.final_success} "
                f"(reached the target: {res.success}), "
                f"final d(b,g) {res.final_gripper_object_distance:.3f} m d(b,y) {res.final_object_target_distance:.3f} m"
                + (" STALLED" if res.stalled else ""),
                flush=True,
            )
        t_eval = time.monotonic() - t0
    except (RuntimeError, TimeoutError) as err:
        print(f"demo failed: {err}", file=sys.stderr)
        for spec in profile.nodes:
            log = out / "logs" / f"{spec.key}.log"
            if log.is_file():
                print(f"--- {log} (tail)", file=sys.stderr)
                print("\n".join(log.read_text().splitlines()[-15:]), file=sys.stderr)
        return 1
    finally:
        if sup.processes:
            sup.shutdown()
        executor.remove_node(runner)
        runner.destroy_node()
        rclpy.try_shutdown()

    summary = summarize(results)
    ref_success = float(np.mean([r["final_success"] for r in reference])) if reference else math.nan
    agree = sum(r.final_success == ref["final_success"] for r, ref in zip(results, reference))
    report.update(
        summary=summary,
        episodes=[r.to_dict() for r in results],
        in_process_place_success=ref_success,
        episodes_agreeing_with_in_process=agree,
        evaluation_seconds=t_eval,
        total_seconds=time.monotonic() - t_start,
    )
    png = None
    if results and not args.no_plot:
        pick = next((r for r in results if r.success), next((r for r in results if r.grasped), results[0]))
        png = plot_trajectory(pick, out / "trajectory.png")
        report["picture"] = str(png)
    (out / "summary.json").write_text(json.dumps(report, indent=2))
    n = len(results)
    print()
    print(f"KLSAC demo summary ({n} episodes over topics, profile '{args.profile}': {' + '.join(keys)})")
    print(f"  grasp success          {sum(r.grasped for r in results)}/{n} ({summary['grasp_success']:.0%})")
    print(f"  place success          {sum(r.final_success for r in results)}/{n} ({summary['final_place_success']:.0%}) "
          f"cube on the target at the end; {sum(r.success for r in results)}/{n} reached it at some step")
    print(
        f"  mean final distance    gripper-object {summary['mean_final_gripper_object_distance']:.3f} m, "
        f"object-target {summary['mean_final_object_target_distance']:.3f} m"
    )
    print(
        f"  policy latency / step  p50 {summary['latency_ms_p50']:.2f} ms, p99 {summary['latency_ms_p99']:.2f} ms "
        f"(/joint_states receipt -> command publish, {summary['commands']} commands; lock-step: includes "
        "waiting for the same-stamp object pose)"
    )
    print(
        f"  policy compute / step  p50 {summary['compute_ms_p50']:.2f} ms, p99 {summary['compute_ms_p99']:.2f} ms "
        "(inputs complete -> command publish)"
    )
    print(
        f"  in-process reference   place success {ref_success:.0%} on the same seeds (ground truth, at the end); "
        f"{agree}/{n} episodes agree"
    )
    if rnd.enabled:
        print(f"  randomization          sim_node {args.randomize}: the same perturbed worlds in both")
    print(f"  stalled episodes       {summary['stalled']}")
    print(f"  evaluation wall time   {t_eval:.1f} s ({summary['mean_episode_wall_time']:.2f} s/episode)")
    if png:
        print(f"  trajectory picture     {png}")
    print(f"  summary                {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
