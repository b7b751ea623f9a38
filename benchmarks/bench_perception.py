"""Perception benchmark: accuracy, per-frame compute time and end-to-end latency.

    .venv/bin/python benchmarks/bench_perception.py [--poses 50] [--repeat 5] [--latency-s 20]

1. Accuracy on frames rendered by the simulated D435i (ur5_sim_bridge, 640x480; falls back
   to perception.synthetic if the simulator is missing): random cube position in the task's
   object region and random yaw; camera calibrated from the calibration marker (averaged over
   5 frames) and held. Position error of the cube centre, yaw error, detection rate.
2. Compute time per 640x480 frame: (a) detection + localisation (``detect`` +
   ``locate_object``), (b) the node's whole per-frame path from message fields (decode rgb8 +
   16UC1, depth to metres, detect, localise). Goal: (a) <= 10 ms.
3. End-to-end latency: the node as its own process, fed by a publisher process at 15 Hz,
   listened to by this process: pose receive time - image stamp (same clock).

Writes benchmarks/results/perception.json and perception.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests" / "perception"
for p in (ROOT / "src" / "klsac_common", ROOT / "src" / "perception", ROOT / "src" / "ur5_sim_bridge", TESTS):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import cv2  # noqa: E402

from perception.conversions import (  # noqa: E402
    CameraIntrinsics,
    depth_to_metres,
    image_to_numpy,
    numpy_to_image_fields,
    to_bgr,
    to_grey,
)
from perception.errors import PerceptionError  # noqa: E402
from perception.localization import CameraCalibrator, ObjectLocalizer  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def machine() -> dict[str, Any]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "unknown"
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f"{kb / 2**20:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory": mem,
        "os": platform.platform(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "load_average_at_start": [round(v, 2) for v in os.getloadavg()],
    }
    try:
        import pybullet  # noqa: F401

        info["pybullet"] = "yes"
    except ImportError:
        info["pybullet"] = "no"
    return info


class Frames:
    """Random-pose frames from the simulator (or synthetic) + ground truth."""

    def __init__(self, n: int, seed: int) -> None:
        self.items: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = []
        rng = np.random.default_rng(seed)
        try:
            from ur5_sim_bridge.envs import UR5GraspEnv

            env = UR5GraspEnv()
            env.reset(seed=seed)
            u = env.unwrapped
            cfg, sc = u.cfg, u._scene
            self.source = "ur5_sim_bridge (pybullet ER_TINY_RENDERER)"
            self.T_base_calib = u.calibration_marker_pose()
            self.T_base_camera = u.camera_pose()
            self.ids = (cfg.object_marker_id, cfg.object_marker_size, cfg.calibration_marker_id,
                        cfg.calibration_marker_size, cfg.object_size)
            (x0, x1), (y0, y1) = cfg.object_region
            for _ in range(n):
                x, y, yaw = rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)
                sc.client.resetBasePositionAndOrientation(
                    sc.cube, [x, y, cfg.target_z], sc.client.getQuaternionFromEuler([0.0, 0.0, yaw]))
                f = u.render_rgbd()
                pos, _ = u.object_pose()
                self.items.append((f.rgb, f.depth_mm, f.K, pos, float(yaw)))
            env.close()
        except ImportError:
            from perception.synthetic import SyntheticScene, render

            self.source = "perception.synthetic (simulator not importable)"
            scene = SyntheticScene()
            self.T_base_calib = scene.T_base_calibration_marker
            self.T_base_camera = scene.T_base_camera
            self.ids = (scene.object_marker_id, scene.object_marker_size, scene.calibration_marker_id,
                        scene.calibration_marker_size, scene.cube_size)
            for _ in range(n):
                yaw = float(rng.uniform(-np.pi, np.pi))
                scene.T_base_cube = SyntheticScene.cube_pose(rng.uniform(0.36, 0.58), rng.uniform(-0.04, 0.26), yaw)
                bgr, depth_mm = render(scene)
                self.items.append((bgr[:, :, ::-1].copy(), depth_mm, scene.K, scene.T_base_cube[:3, 3], yaw))

    def localizer(self) -> ObjectLocalizer:
        oid, osize, cid, csize, cube = self.ids
        return ObjectLocalizer(object_marker_id=oid, object_marker_size_m=osize, object_centre_offset_m=cube / 2,
                               calibration_marker_id=cid, calibration_marker_size_m=csize,
                               T_base_calibration_marker=self.T_base_calib)


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"n": int(a.size), "median": float(np.median(a)), "mean": float(a.mean()),
            "p90": float(np.percentile(a, 90)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def accuracy_and_timing(frames: Frames, repeat: int) -> dict[str, Any]:
    loc = frames.localizer()
    cal = CameraCalibrator(n_frames=5)
    pos_err, yaw_err, misses, evaluated = [], [], 0, 0
    t_core, t_full, c_core, c_full = [], [], [], []
    for rgb, depth_mm, K, true_pos, true_yaw in frames.items:
        intr = CameraIntrinsics(K)
        bgr = to_bgr(rgb, "rgb8")
        depth_m = depth_to_metres(depth_mm, "16UC1")
        dets = loc.detect(bgr)
        if not cal.calibrated:
            cal.add(loc.calibration_sample(dets, depth_m, intr))
            if not cal.calibrated:
                continue
        T_bc = cal.T_base_camera
        assert T_bc is not None
        evaluated += 1
        try:
            obj = loc.locate_object(dets, depth_m, intr, T_bc)
        except PerceptionError:
            misses += 1
            continue
        pos_err.append(1000 * float(np.linalg.norm(obj.position - true_pos)))
        d = (obj.yaw - true_yaw + np.pi) % (2 * np.pi) - np.pi
        yaw_err.append(float(np.degrees(abs(d))))
        cf = numpy_to_image_fields(rgb, "rgb8")
        df = numpy_to_image_fields(depth_mm, "16UC1")
        for _ in range(repeat):
            t0, p0 = time.perf_counter(), time.process_time()
            dd = loc.detect(bgr)
            loc.locate_object(dd, depth_m, intr, T_bc)
            t1, p1 = time.perf_counter(), time.process_time()
            b = to_grey(image_to_numpy(cf.data, "rgb8", cf.height, cf.width, cf.step), "rgb8")
            dm = depth_to_metres(image_to_numpy(df.data, "16UC1", df.height, df.width, df.step), "16UC1")
            loc.locate_object(loc.detect(b), dm, intr, T_bc)
            t2, p2 = time.perf_counter(), time.process_time()
            t_core.append(1000 * (t1 - t0))
            t_full.append(1000 * (t2 - t1))
            c_core.append(1000 * (p1 - p0))
            c_full.append(1000 * (p2 - p1))
    T_bc = cal.T_base_camera
    cam_err = None if T_bc is None else 1000 * float(np.linalg.norm(T_bc[:3, 3] - frames.T_base_camera[:3, 3]))
    return {
        "frames": len(frames.items),
        "calibration_frames": cal.n_frames,
        "evaluated": evaluated,
        "detection_rate": (evaluated - misses) / max(evaluated, 1),
        "position_error_mm": _stats(pos_err),
        "yaw_error_deg": _stats(yaw_err),
        "time_detect_localise_ms": _stats(t_core),
        "time_node_frame_path_ms": _stats(t_full),
        "cpu_detect_localise_ms": _stats(c_core),
        "cpu_node_frame_path_ms": _stats(c_full),
        "camera_position_error_mm": cam_err,
    }


def latency(seconds: float) -> dict[str, Any]:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from perception_testutils import ros_env

    domain = random.SystemRandom().randint(30, 200)
    env = ros_env(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    node = subprocess.Popen(
        [sys.executable, "-m", "perception.object_localizer_node", "--ros-args",
         "--params-file", str(ROOT / "src" / "perception" / "config" / "perception.yaml"), "-p", "calibration_frames:=5"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    listener = rclpy.create_node("latency_listener", context=ctx)
    lat: list[float] = []

    def cb(msg: Any) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        lat.append(1000 * (time.time() - stamp))

    listener.create_subscription(PoseStamped, "/klsac/object_pose", cb, 50)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(listener)
    gt = RESULTS / ".latency_gt.json"
    pub = None
    try:
        pub = subprocess.Popen(
            [sys.executable, str(TESTS / "perception_frame_publisher.py"), "--source", "sim", "--poses", "1",
             "--hold", str(seconds), "--rate", "15", "--wait", "0.5", "--gt", str(gt)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        end = time.monotonic() + seconds + 60
        while pub.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        for proc in (pub, node):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        ex.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown(context=ctx)
        gt.unlink(missing_ok=True)
    published = int(round(seconds * 15))
    return {"rate_hz": 15, "frames_published": published, "poses_received": len(lat),
            "latency_ms": _stats(lat[5:] if len(lat) > 10 else lat) if lat else None}


def write_markdown(res: dict[str, Any], path: Path) -> None:
    m, a = res["machine"], res["accuracy"]
    pe, ye = a["position_error_mm"], a["yaw_error_deg"]
    tc, tf = a["time_detect_localise_ms"], a["time_node_frame_path_ms"]
    cc, cf = a["cpu_detect_localise_ms"], a["cpu_node_frame_path_ms"]
    lines = [
        "# Perception benchmark (object_localizer)",
        "",
        f"Generated {res['generated']} by `benchmarks/bench_perception.py`.",
        "",
        "## Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} cores; memory {m['memory']}",
        f"- {m['os']}; Python {m['python']}, OpenCV {m['opencv']}, numpy {m['numpy']}",
        f"- load average at start {m['load_average_at_start']}, at end {res['load_average_at_end']} "
        "(other jobs shared the cores: wall-clock times are pessimistic; CPU time is the "
        "process's own use)",
        "",
        f"## Accuracy ({a['frames']} random cube poses, 640x480, source: {res['source']})",
        "",
        f"Camera calibrated from the calibration marker over the first {a['calibration_frames']} frames, then held; "
        f"{a['evaluated']} frames evaluated.",
        "",
        "| metric | median | mean | p90 | max | goal |",
        "|---|---|---|---|---|---|",
        f"| cube-centre position error [mm] | {pe['median']:.2f} | {pe['mean']:.2f} | {pe['p90']:.2f} | "
        f"{pe['max']:.2f} | median <= 2, max <= 5 |",
        f"| yaw error [deg] | {ye['median']:.2f} | {ye['mean']:.2f} | {ye['p90']:.2f} | {ye['max']:.2f} | "
        "median <= 2 |",
        "",
        f"Detection rate: {a['detection_rate']:.3f}. Calibrated camera position error: "
        f"{a['camera_position_error_mm']:.2f} mm (object errors partly cancel it: both markers are "
        "measured with the same camera).",
        "",
        "## Compute time per 640x480 frame (one process, OpenCV default threading)",
        "",
        "| path | median | mean | p90 | p99 | max | goal |",
        "|---|---|---|---|---|---|---|",
        f"| detect + localise [ms] | {tc['median']:.2f} | {tc['mean']:.2f} | {tc['p90']:.2f} | {tc['p99']:.2f} | "
        f"{tc['max']:.2f} | <= 10 |",
        f"| node frame path (decode rgb8->grey + 16UC1->m, detect, localise) [ms] | {tf['median']:.2f} | "
        f"{tf['mean']:.2f} | {tf['p90']:.2f} | {tf['p99']:.2f} | {tf['max']:.2f} | |",
        f"| detect + localise, CPU time [ms] | {cc['median']:.2f} | {cc['mean']:.2f} | {cc['p90']:.2f} | "
        f"{cc['p99']:.2f} | {cc['max']:.2f} | |",
        f"| node frame path, CPU time [ms] | {cf['median']:.2f} | {cf['mean']:.2f} | {cf['p90']:.2f} | "
        f"{cf['p99']:.2f} | {cf['max']:.2f} | |",
        "",
    ]
    lat = res.get("latency")
    if lat and lat.get("latency_ms"):
        lm = lat["latency_ms"]
        lines += [
            "## End-to-end latency (image stamp -> pose received)",
            "",
            "Three processes: simulator frame publisher (rgb8 + 16UC1 + camera_info at "
            f"{lat['rate_hz']} Hz, reliable) -> object_localizer -> listener; same clock.",
            "",
            f"{lat['poses_received']} poses for {lat['frames_published']} frames published "
            "(the first frames go to the calibration).",
            "",
            "| median | mean | p90 | p99 | max |",
            "|---|---|---|---|---|",
            f"| {lm['median']:.1f} ms | {lm['mean']:.1f} ms | {lm['p90']:.1f} ms | {lm['p99']:.1f} ms | "
            f"{lm['max']:.1f} ms |",
            "",
            "Includes serialisation of ~1.5 MB per frame pair, DDS transport, deserialisation and the "
            "frame path above.",
            "",
        ]
    path.write_text("\n".join(lines))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5, help="timing repetitions per frame")
    ap.add_argument("--latency-s", type=float, default=20.0, help="0 skips the latency run")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {"generated": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "machine": machine()}
    frames = Frames(args.poses, args.seed)
    res["source"] = frames.source
    res["accuracy"] = accuracy_and_timing(frames, args.repeat)
    print(json.dumps(res["accuracy"], indent=1), flush=True)
    if args.latency_s > 0:
        res["latency"] = latency(args.latency_s)
        print(json.dumps(res["latency"], indent=1), flush=True)
    res["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    (RESULTS / "perception.json").write_text(json.dumps(res, indent=1))
    write_markdown(res, RESULTS / "perception.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
