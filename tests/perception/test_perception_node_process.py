"""object_localizer as its own process, fed by a separate publisher process.

Three processes: the node (``python -m perception.object_localizer_node``), the frame
publisher (``perception_frame_publisher.py``: simulator or synthetic renders on the
realsense-ros topics) and this test, which listens on /klsac/object_pose and compares each
pose with the publisher's ground truth (matched by image stamp).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from perception_testutils import ROOT, add_sim_path, random_domain_id, ros_env, yaw_error_deg

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402

from klsac_common.geometry import quaternion_to_rotation, yaw_of  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / "perception_frame_publisher.py"
WORKCELL_YAML = ROOT / "src" / "perception" / "config" / "perception.yaml"


def _sim_available() -> bool:
    add_sim_path()
    try:
        import ur5_sim_bridge.envs  # noqa: F401
    except Exception:  # noqa: BLE001 - any import problem means: no simulator here
        return False
    return True


def _terminate(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
            return None
    return proc.returncode


class Listener:
    def __init__(self, domain_id: int) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("pose_listener", context=self.ctx)
        self.poses: list[tuple[float, Any]] = []
        self.node.create_subscription(PoseStamped, "/klsac/object_pose", self._cb, 50)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _cb(self, msg: Any) -> None:
        self.poses.append((time.time(), msg))

    def spin_while(self, alive: Any, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end and alive():
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def domain() -> Iterator[int]:
    yield random_domain_id()


def _run(domain_id: int, tmp_path: Path, source: str, node_args: list[str], poses: int, hold: float
         ) -> tuple[list[dict[str, Any]], list[tuple[float, Any]], int | None, str]:
    env = ros_env(domain_id)
    gt_path = tmp_path / "gt.json"
    node_log = (tmp_path / "node.log").open("w")
    node = subprocess.Popen(
        [sys.executable, "-m", "perception.object_localizer_node", "--ros-args", *node_args],
        env=env, stdout=node_log, stderr=subprocess.STDOUT,
    )
    pub = None
    listener = Listener(domain_id)
    node_rc = None
    try:
        pub = subprocess.Popen(
            [sys.executable, str(PUBLISHER), "--source", source, "--poses", str(poses), "--hold", str(hold),
             "--rate", "10", "--wait", "0.5", "--first-until", "/klsac/object_pose", "--gt", str(gt_path)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        listener.spin_while(lambda: pub.poll() is None, timeout=60.0 + poses * hold)
        listener.spin_while(lambda: True, timeout=0.5)  # last in-flight poses
        assert pub.poll() == 0, pub.communicate()[0] if pub.poll() is not None else "publisher hung"
        assert node.poll() is None, "node died: " + (tmp_path / "node.log").read_text()
    finally:
        if pub is not None:
            _terminate(pub)
        node_rc = _terminate(node)
        listener.close()
        node_log.close()
    gt = json.loads(gt_path.read_text())
    return gt, listener.poses, node_rc, (tmp_path / "node.log").read_text()


def _evaluate(gt: list[dict[str, Any]], poses: list[tuple[float, Any]]) -> dict[str, Any]:
    per_pose: dict[int, list[tuple[float, float]]] = {g["index"]: [] for g in gt}
    latency = []
    for recv, msg in poses:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        g = next((g for g in gt if g["t_start"] - 1e-6 <= stamp <= g["t_end"] + 1e-6), None)
        assert g is not None, f"pose stamp {stamp} is not an image stamp"
        assert msg.header.frame_id == "base_link"
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        q = msg.pose.orientation
        yaw = yaw_of(quaternion_to_rotation([q.x, q.y, q.z, q.w]))
        per_pose[g["index"]].append((1000 * float(np.linalg.norm(p - g["position"])), yaw_error_deg(yaw, g["yaw"])))
        latency.append(1000 * (recv - stamp))
    return {"per_pose": per_pose, "latency_ms": latency}


@pytest.mark.skipif(not _sim_available(), reason="ur5_sim_bridge.envs not importable")
def test_node_process_localises_simulator_frames(domain: int, tmp_path: Path) -> None:
    gt, poses, rc, log = _run(
        domain, tmp_path, "sim",
        ["--params-file", str(WORKCELL_YAML), "-p", "calibration_frames:=3"], poses=3, hold=2.0,
    )
    res = _evaluate(gt, poses)
    print("sim cross-process:", {k: np.round([e for e, _ in v], 2).tolist() for k, v in res["per_pose"].items()},
          "latency ms median", np.median(res["latency_ms"]))
    for idx, errs in res["per_pose"].items():
        assert errs, f"no pose published for ground-truth pose {idx}; node log:\n{log}"
        pos = [e for e, _ in errs]
        assert np.median(pos) <= 3.0 and max(pos) <= 5.0, (idx, pos)
        assert np.median([y for _, y in errs]) <= 2.0
    assert np.median(res["latency_ms"]) < 500.0
    assert rc == 0, log  # SIGINT -> clean shutdown
    assert "camera calibrated" in log


def test_node_process_synthetic_frames_fixed_extrinsic(domain: int, tmp_path: Path) -> None:
    from klsac_common.geometry import transform_to_pose
    from perception.synthetic import SyntheticScene

    extrinsic = ",".join(f"{v:.9f}" for v in transform_to_pose(SyntheticScene().T_base_camera))
    gt, poses, rc, log = _run(
        domain, tmp_path, "synthetic",
        ["-p", "calibration_mode:=fixed", "-p", f"camera_extrinsic:=[{extrinsic}]"], poses=2, hold=3.0,  # a loaded machine may start the node late
    )
    res = _evaluate(gt, poses)
    for idx, errs in res["per_pose"].items():
        assert errs, f"no pose for ground-truth pose {idx}; node log:\n{log}"
        assert max(e for e, _ in errs) <= 3.0
    assert rc == 0, log


@pytest.mark.parametrize("param, field", [("input_reliability:=lossy", "input_reliability"),
                                          ("object_marker_id:=5000", "object_marker_id")])
def test_bad_parameter_is_one_clear_line(param: str, field: str, domain: int) -> None:
    """object_localizer started with a bad parameter prints ``object_localizer: cannot start:``
    naming the parameter and exits 2, without a traceback (the shared node entry)."""
    proc = subprocess.run([str(ROOT / "bin" / "klsac-run"), "perception", "object_localizer", "--ros-args",
                           "-p", param], capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**ros_env(domain)})
    assert proc.returncode == 2, (proc.stdout[-1500:], proc.stderr[-1500:])
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("object_localizer: cannot start:")]
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in proc.stderr
