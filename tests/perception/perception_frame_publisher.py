"""Stand-alone publisher process: RealSense-like topics from the simulator or a synthetic scene.

Used by the cross-process tests and the latency benchmark. For each of ``--poses`` random
cube poses it renders one aligned RGB-D frame and republishes it (fresh stamps) on the
realsense-ros topics for ``--hold`` seconds at ``--rate`` Hz, then writes the ground truth
(cube centre, yaw, stamp interval of each pose) as JSON to ``--gt``.

    python perception_frame_publisher.py --source sim --poses 3 --hold 2 --gt gt.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
for p in (ROOT / "src" / "perception", ROOT / "src" / "ur5_sim_bridge", ROOT / "src" / "klsac_common", HERE):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))


class SimSource:
    """Frames from ``ur5_sim_bridge.envs.UR5GraspEnv`` (pybullet TinyRenderer)."""

    def __init__(self, seed: int) -> None:
        from ur5_sim_bridge.envs import UR5GraspEnv

        self.env = UR5GraspEnv()
        self.env.reset(seed=seed)
        self.u = self.env.unwrapped
        self.rng = np.random.default_rng(seed)

    def next(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        cfg, sc = self.u.cfg, self.u._scene
        (x0, x1), (y0, y1) = cfg.object_region
        x, y, yaw = self.rng.uniform(x0, x1), self.rng.uniform(y0, y1), self.rng.uniform(-np.pi, np.pi)
        # reset() only places the cube axis-aligned: set a random yaw on the pybullet body
        sc.client.resetBasePositionAndOrientation(
            sc.cube, [x, y, cfg.target_z], sc.client.getQuaternionFromEuler([0.0, 0.0, yaw])
        )
        frame = self.u.render_rgbd()
        pos, _ = self.u.object_pose()
        gt = {"position": [float(v) for v in pos], "yaw": float(yaw),
              "T_base_camera": frame.T_base_camera.tolist()}
        return frame.rgb, frame.depth_mm, frame.K, gt


class SyntheticSource:
    """Frames from :mod:`perception.synthetic` (exact ground truth, no simulator)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def next(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        from perception.synthetic import SyntheticScene, render

        scene = SyntheticScene()
        x, y, yaw = self.rng.uniform(0.36, 0.58), self.rng.uniform(-0.04, 0.26), self.rng.uniform(-np.pi, np.pi)
        scene.T_base_cube = SyntheticScene.cube_pose(x, y, yaw)
        bgr, depth_mm = render(scene)
        gt = {"position": [float(v) for v in scene.T_base_cube[:3, 3]], "yaw": float(yaw),
              "T_base_camera": scene.T_base_camera.tolist()}
        return np.ascontiguousarray(bgr[:, :, ::-1]), depth_mm, scene.K, gt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--source", choices=("sim", "synthetic"), default="sim")
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--hold", type=float, default=2.0, help="seconds per pose")
    ap.add_argument("--rate", type=float, default=15.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wait", type=float, default=0.0, help="extra seconds to wait before publishing")
    ap.add_argument("--wait-subscribers", type=float, default=30.0,
                    help="wait up to this long until every topic has a subscriber")
    ap.add_argument("--first-until", default="",
                    help="hold the first pose until a PoseStamped arrives on this topic (at most "
                         "--wait-subscribers s), then --hold s more: the node's start-up (discovery, "
                         "calibration frames) under load no longer eats the first pose's window")
    ap.add_argument("--gt", type=Path, required=True)
    args = ap.parse_args()

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from perception_testutils import camera_info_msg, image_msg
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import CameraInfo, Image

    source: Any = SimSource(args.seed) if args.source == "sim" else SyntheticSource(args.seed)
    rclpy.init()
    node = rclpy.create_node("frame_publisher")
    qos = QoSProfile(depth=5)  # reliable, like realsense-ros' default
    pub_c = node.create_publisher(Image, "/camera/camera/color/image_raw", qos)
    pub_d = node.create_publisher(Image, "/camera/camera/aligned_depth_to_color/image_raw", qos)
    pub_i = node.create_publisher(CameraInfo, "/camera/camera/color/camera_info", qos)
    records: list[dict[str, Any]] = []
    outputs: list[Any] = []
    if args.first_until:
        node.create_subscription(PoseStamped, args.first_until, outputs.append, 10)
    try:
        deadline = time.monotonic() + args.wait_subscribers
        while time.monotonic() < deadline and min(
            pub.get_subscription_count() for pub in (pub_c, pub_d, pub_i)
        ) == 0:
            time.sleep(0.05)
        time.sleep(args.wait)
        for k in range(args.poses):
            rgb, depth_mm, K, gt = source.next()
            h, w = depth_mm.shape
            t_start = None
            end = time.monotonic() + args.hold
            first_until = time.monotonic() + args.wait_subscribers if k == 0 and args.first_until else 0.0
            period = 1.0 / args.rate
            next_t = time.monotonic()
            while time.monotonic() < end or (not outputs and time.monotonic() < first_until):
                if first_until and not outputs:
                    rclpy.spin_once(node, timeout_sec=0.0)
                    end = time.monotonic() + args.hold
                now = node.get_clock().now()
                stamp_s = now.nanoseconds * 1e-9
                t_start = stamp_s if t_start is None else t_start
                c = image_msg(rgb, "rgb8", stamp_s)
                d = image_msg(depth_mm, "16UC1", stamp_s)
                c.header.stamp = d.header.stamp = now.to_msg()
                info = camera_info_msg(K, w, h)
                info.header.stamp = c.header.stamp
                pub_i.publish(info)
                pub_c.publish(c)
                pub_d.publish(d)
                next_t += period
                time.sleep(max(0.0, next_t - time.monotonic()))
            records.append({"index": k, **gt, "t_start": t_start, "t_end": node.get_clock().now().nanoseconds * 1e-9})
            args.gt.write_text(json.dumps(records))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
