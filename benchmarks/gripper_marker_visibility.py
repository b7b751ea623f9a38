"""Issue 17, finding 10 (docs/sim2real.md): the gripper's marker on rendered frames.

For the scripted expert and the shipped cell models, along nominal episodes: how often the
localiser finds the gripper's marker (ArUco + depth, its own frame, 3-D orientation), how far
the gripper centre it gives (``kinematics.gripper_centre_in_marker``) is from the kinematics of
the simulated joints, and how often ``task.marker_visible`` (the in-process model of when the
marker is found, used by ``RandomizedEnv``) agrees with the localiser. Writes ``OUT.json`` and
``OUT.md``.

Run::

    .venv/bin/python benchmarks/gripper_marker_visibility.py [--episodes 10]
        [--out benchmarks/results/gripper_marker_visibility]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_common", "klsac_core", "ur5_sim_bridge", "perception"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import git_commit, machine, write_results  # noqa: E402

EVAL_SEED = 1000


def measure(policy: str, obstacles: bool, episodes: int) -> dict[str, Any]:
    """Frame counts (predicted visible x found) and the localised gripper centre's errors."""
    from klsac_core.policy import ActorPolicy
    from perception.conversions import CameraIntrinsics, depth_to_metres, to_bgr
    from perception.errors import PerceptionError
    from perception.localization import ObjectLocalizer
    from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert, UR5GraspEnv
    from ur5_sim_bridge.envs.kinematics import (
        fk_flange,
        gripper_centre,
        gripper_centre_in_marker,
        rpy_transform,
    )
    from ur5_sim_bridge.envs.task import marker_visible

    cfg = dataclasses.replace(EnvConfig(), action_reference="setpoint", observe_setpoint=True,
                              observe_measured_gripper=True, observe_camera_gripper=True)
    env = UR5GraspEnv(cfg, obstacles=obstacles)
    loc = ObjectLocalizer(object_marker_id=cfg.gripper_marker_id, object_marker_size_m=cfg.gripper_marker_size,
                          object_centre_offset_m=0.0, orientation="full", dictionary=cfg.aruco_dictionary)
    offset = gripper_centre_in_marker(cfg.gripper_marker_mount)
    actor = None if policy == "expert" else ActorPolicy.from_checkpoint(ROOT / policy)
    table = np.zeros((2, 2), dtype=int)  # [predicted visible][found]
    errors: list[float] = []
    try:
        for ep in range(episodes):
            obs, info = env.reset(seed=EVAL_SEED + ep)
            expert = ScriptedExpert(cfg)
            for _ in range(cfg.max_episode_steps):
                frame = env.render_rgbd()
                q = env.joint_positions()
                predicted = marker_visible(fk_flange(q) @ rpy_transform(cfg.gripper_marker_mount), env.camera_pose(),
                                           env.camera_intrinsics(), cfg.camera_width, cfg.camera_height,
                                           cfg.gripper_marker_size)
                detections = loc.detect(to_bgr(frame.rgb, "rgb8"))
                table[int(predicted), int(cfg.gripper_marker_id in detections)] += 1
                intr = CameraIntrinsics(K=np.asarray(frame.K, dtype=np.float64), width=frame.width,
                                        height=frame.height)
                try:
                    pose = loc.locate_object(detections, depth_to_metres(frame.depth_mm, "16UC1"), intr,
                                             frame.T_base_camera)
                except PerceptionError:
                    pass
                else:
                    g = pose.T_base_object[:3, :3] @ offset + pose.position
                    errors.append(float(np.linalg.norm(g - gripper_centre(q))))
                action = expert.act(obs, info) if actor is None else actor.predict(obs)
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
    finally:
        env.close()
    n = int(table.sum())
    e = np.asarray(errors) * 1e3
    return {"policy": policy, "obstacles": obstacles, "frames": n, "table": table.tolist(),
            "found": float(table[:, 1].sum() / n), "agreement": float((table[0, 0] + table[1, 1]) / n),
            "found_but_predicted_hidden": int(table[0, 1]),
            "error_mm": {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
                         "n": len(errors)}}


def render(res: dict[str, Any]) -> str:
    rows = [f"| {r['policy']}{' (obstacles)' if r['obstacles'] else ''} | {r['frames']} | {100 * r['found']:.1f} % | "
            f"{100 * r['agreement']:.1f} % | {r['found_but_predicted_hidden']} | {r['error_mm']['median']:.2f} / "
            f"{r['error_mm']['p95']:.2f} / {r['error_mm']['max']:.2f} |" for r in res["runs"]]
    return "\n".join([
        "# The gripper's marker on rendered frames (issue 17, finding 10)", "",
        f"`{res['command']}` at commit `{res['commit'][:10]}`; nominal episodes from reset seed {EVAL_SEED}, "
        "640x480 frames of the simulated D435i, `EnvConfig.gripper_marker_*` defaults.", "",
        "| policy | frames | marker found | `marker_visible` agrees | found but predicted hidden | gripper centre "
        "error [mm] median / p95 / max |",
        "| --- | --- | --- | --- | --- | --- |", *rows, "",
        f"Machine: {', '.join(f'{k} {v}' for k, v in res['machine'].items())}.", ""])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "gripper_marker_visibility")
    args = ap.parse_args()
    if args.episodes < 1:
        ap.error("--episodes: must be >= 1")
    runs = [measure("expert", False, args.episodes), measure("models/ur5_grasp_cell", False, args.episodes),
            measure("models/ur5_grasp_obstacles_cell", True, args.episodes)]
    res = {"runs": runs, "episodes": args.episodes, "commit": git_commit(), "machine": machine(),
           "command": " ".join([".venv/bin/python benchmarks/gripper_marker_visibility.py", *sys.argv[1:]])}
    write_results(args.out, res, render(res))
    print(render(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
