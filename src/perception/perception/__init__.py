"""ArUco + aligned-depth object localisation for a RealSense D435i (library + ROS 2 node).

The library modules (``aruco``, ``conversions``, ``geometry``, ``localization``, ``sync``,
``status``, ``synthetic``) need only numpy and OpenCV; only ``object_localizer_node`` imports
rclpy and message packages.
"""

from perception.aruco import ArucoMarkerDetector, MarkerDetection, select_aruco_api
from perception.conversions import (
    CameraIntrinsics,
    camera_info_to_intrinsics,
    depth_to_metres,
    image_msg_to_numpy,
    image_to_numpy,
    numpy_to_image_fields,
)
from perception.errors import PerceptionError
from perception.localization import CameraCalibrator, ObjectLocalizer, ObjectPose

__all__ = [
    "ArucoMarkerDetector",
    "CameraCalibrator",
    "CameraIntrinsics",
    "MarkerDetection",
    "ObjectLocalizer",
    "ObjectPose",
    "PerceptionError",
    "camera_info_to_intrinsics",
    "depth_to_metres",
    "image_msg_to_numpy",
    "image_to_numpy",
    "numpy_to_image_fields",
    "select_aruco_api",
]
