"""Shared helpers of the perception tests (module name unique across tests/ on purpose)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
PERCEPTION_SRC = ROOT / "src" / "perception"
SIM_SRC = ROOT / "src" / "ur5_sim_bridge"
COMMON_SRC = ROOT / "src" / "klsac_common"


class LegacyArucoShim:
    """The OpenCV <= 4.6 ArUco API (Ubuntu 24.04 python3-opencv) on top of the 4.7+/5.x one.

    Exposes ``Dictionary_get``, ``DetectorParameters_create`` and the free function
    ``detectMarkers(image, dictionary, parameters=...)`` plus the ``DICT_*`` and
    ``CORNER_REFINE_*`` constants, and deliberately *not* ``ArucoDetector`` or
    ``getPredefinedDictionary``, so code under test must take its legacy branch.
    """

    def __init__(self) -> None:
        for name in dir(cv2.aruco):
            if name.startswith(("DICT_", "CORNER_REFINE_")):
                setattr(self, name, getattr(cv2.aruco, name))
        self.calls: list[str] = []

    def Dictionary_get(self, dict_id: int) -> Any:  # noqa: N802 - legacy OpenCV name
        self.calls.append("Dictionary_get")
        return cv2.aruco.getPredefinedDictionary(dict_id)

    def DetectorParameters_create(self) -> Any:  # noqa: N802 - legacy OpenCV name
        self.calls.append("DetectorParameters_create")
        return cv2.aruco.DetectorParameters()

    def detectMarkers(self, image: np.ndarray, dictionary: Any, parameters: Any = None) -> Any:  # noqa: N802
        self.calls.append("detectMarkers")
        params = cv2.aruco.DetectorParameters() if parameters is None else parameters
        return cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(image)


def random_domain_id() -> int:
    # imported here: child processes import this module without tests/ on their path
    from ros_domains import domain_id

    return domain_id(30, 200)


def ros_env(domain_id: int) -> dict[str, str]:
    """Environment for a child ROS process: isolated domain, localhost discovery, our sources."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    paths = [str(PERCEPTION_SRC), str(SIM_SRC), str(COMMON_SRC), str(Path(__file__).resolve().parent)]
    if env.get("PYTHONPATH"):
        paths.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def image_msg(array: np.ndarray, encoding: str, stamp_s: float, frame_id: str = "camera_color_optical_frame",
              is_bigendian: bool = False) -> Any:
    from sensor_msgs.msg import Image

    from perception.conversions import numpy_to_image_fields

    f = numpy_to_image_fields(array, encoding, is_bigendian)
    msg = Image()
    msg.header.stamp.sec = int(stamp_s)
    msg.header.stamp.nanosec = int(round((stamp_s - int(stamp_s)) * 1e9))
    msg.header.frame_id = frame_id
    msg.height, msg.width, msg.encoding = f.height, f.width, f.encoding
    msg.is_bigendian, msg.step, msg.data = f.is_bigendian, f.step, f.data
    return msg


def camera_info_msg(K: np.ndarray, width: int, height: int, stamp_s: float = 0.0) -> Any:
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    msg.header.stamp.sec = int(stamp_s)
    msg.header.stamp.nanosec = int(round((stamp_s - int(stamp_s)) * 1e9))
    msg.header.frame_id = "camera_color_optical_frame"
    msg.width, msg.height = width, height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [float(v) for v in np.asarray(K, dtype=float).reshape(9)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:3, :3] = K
    msg.p = [float(v) for v in P.reshape(12)]
    return msg


def pose_list(T: np.ndarray) -> list[float]:
    from klsac_common.geometry import transform_to_pose

    return transform_to_pose(T)


def yaw_error_deg(a: float, b: float, period: float = 2 * np.pi) -> float:
    """Smallest angle between two yaws modulo ``period`` (degrees)."""
    d = (a - b + period / 2) % period - period / 2
    return float(np.degrees(abs(d)))


def add_sim_path() -> None:
    if str(SIM_SRC) not in sys.path:
        sys.path.insert(0, str(SIM_SRC))
