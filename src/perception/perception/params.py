"""Parameters of the object_localizer node: one table, declared with descriptors.

Kept apart from the node so the defaults, ranges and the YAML files can be checked without
spinning a graph (tests compare ``config/*.yaml`` against :data:`PARAMETERS`).
"""

from __future__ import annotations

from klsac_common.params import ParamSpec

__all__ = ["PARAMETERS", "DYNAMIC", "ParamSpec"]


_IDENTITY_POSE = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]

PARAMETERS: tuple[ParamSpec, ...] = (
    # topics / frames
    ParamSpec("color_topic", "camera/camera/color/image_raw", "colour image (rgb8/bgr8/mono8)"),
    ParamSpec(
        "depth_topic",
        "camera/camera/aligned_depth_to_color/image_raw",
        "depth aligned to colour (16UC1 mm or 32FC1 m)",
    ),
    ParamSpec("camera_info_topic", "camera/camera/color/camera_info", "colour camera_info"),
    ParamSpec("pose_topic", "klsac/object_pose", "geometry_msgs/PoseStamped output"),
    ParamSpec("marker_topic", "klsac/object_marker", "visualization_msgs/Marker output"),
    ParamSpec("base_frame", "base_link", "frame_id of the published pose (robot base)"),
    ParamSpec(
        "publish_tf",
        True,
        "publish the extrinsic on /tf_static (base_frame -> camera_frame, latched) and the "
        "cube on /tf (base_frame -> object_frame, image stamp)",
    ),
    ParamSpec(
        "camera_frame",
        "camera_color_optical_frame",
        "tf frame of the calibrated colour optical frame (realsense-ros' name; a frame has one "
        "parent: start realsense-ros with publish_tf:=false or pick another name)",
    ),
    ParamSpec("object_frame", "klsac_cube", "tf frame of the detected cube ('' = none)"),
    ParamSpec(
        "input_reliability",
        "reliable",
        "QoS reliability of the input subscriptions: reliable (realsense-ros default; large "
        "images arrive whole) or best_effort (needed if the driver publishes best effort)",
        choices=("best_effort", "reliable"),
    ),
    ParamSpec("input_queue_depth", 5, "QoS history depth of the input subscriptions", (1, 100)),
    # markers / object
    ParamSpec("aruco_dictionary", "DICT_4X4_50", "predefined ArUco dictionary name"),
    ParamSpec(
        "corner_refinement",
        "contour",
        "ArUco corner refinement",
        choices=("none", "subpix", "contour", "apriltag"),
    ),
    ParamSpec("object_marker_id", 1, "id of the marker on the object's top face", (0, 1000)),
    ParamSpec("object_marker_size_m", 0.032, "side of the object marker's black square (m)", (0.001, 1.0)),
    ParamSpec("object_size_m", 0.04, "cube edge (m), used for the RViz marker", (0.001, 1.0)),
    ParamSpec(
        "object_centre_offset_m",
        0.02,
        "reported point = marker centre moved this far along the inward marker normal: "
        "half the cube edge -> cube centre, 0 -> top-face centre (m)",
        (-1.0, 1.0),
    ),
    ParamSpec(
        "orientation_mode",
        "yaw_only",
        "yaw_only: rotation about base z by the marker yaw; full: marker 3-D orientation",
        choices=("yaw_only", "full"),
    ),
    ParamSpec("use_depth_normal", True, "correct the PnP tilt with the depth-plane normal"),
    # depth sampling
    ParamSpec("depth_scale", 0.001, "metres per unit of a 16UC1 depth image", (1e-6, 1.0)),
    ParamSpec("depth_min_m", 0.1, "smallest valid depth (m)", (0.0, 100.0)),
    ParamSpec("depth_max_m", 5.0, "largest valid depth (m)", (0.0, 100.0)),
    ParamSpec("depth_min_valid_px", 12, "valid depth pixels needed inside a marker", (1, 100000)),
    ParamSpec("depth_shrink", 0.8, "depth is sampled inside the marker quad scaled by this", (0.1, 1.0)),
    # calibration
    ParamSpec(
        "calibration_mode",
        "marker",
        "marker: extrinsic from the calibration marker; fixed: from camera_extrinsic",
        choices=("marker", "fixed"),
    ),
    ParamSpec("calibration_marker_id", 0, "id of the fixed calibration marker", (0, 1000)),
    ParamSpec("calibration_marker_size_m", 0.08, "side of the calibration marker (m)", (0.001, 2.0)),
    ParamSpec(
        "calibration_marker_pose",
        _IDENTITY_POSE,
        "calibration marker pose in base_frame [x, y, z, qx, qy, qz, qw] (marker frame: "
        "x right, y up in the printed marker, z out of it)",
    ),
    ParamSpec("calibration_frames", 10, "frames averaged for the marker calibration", (1, 1000)),
    ParamSpec(
        "calibration_max_spread_m",
        0.01,
        "calibration samples farther than this from the median are rejected (m)",
        (0.0, 10.0),
    ),
    ParamSpec(
        "camera_extrinsic",
        _IDENTITY_POSE,
        "fixed mode: T_base_camera of the colour optical frame [x, y, z, qx, qy, qz, qw]",
    ),
    ParamSpec(
        "recalibrate",
        False,
        "set to true to discard the calibration and re-estimate it from the next frames",
        read_only=False,
    ),
    ParamSpec(
        "recalibrate_min_interval_s",
        5.0,
        "a recalibrate request (service or parameter) sooner than this after the last one is "
        "refused: nobody on the domain can keep the camera uncalibrated (s)",
        (0.0, 3600.0),
    ),
    ParamSpec(
        "recalibration_period_s",
        0.0,
        "re-run the marker calibration this often (the old one is used meanwhile); 0 = never",
        (0.0, 1e6),
        read_only=False,
    ),
    # synchronisation / health
    ParamSpec("sync_tolerance_s", 0.02, "largest colour/depth stamp difference paired (s)", (0.0, 1.0)),
    ParamSpec("sync_queue_size", 5, "unmatched frames kept per stream", (1, 100)),
    ParamSpec("stale_timeout_s", 1.0, "no pair for this long -> stale_input (s)", (0.01, 3600.0)),
    ParamSpec("diagnostics_period_s", 1.0, "period of /diagnostics messages (s)", (0.01, 3600.0)),
    ParamSpec("log_throttle_s", 10.0, "repeat a log of a persisting fault at most this often (s)", (0.0, 3600.0)),
    ParamSpec("marker_lifetime_s", 0.5, "RViz marker lifetime (s)", (0.0, 3600.0)),
)

#: parameters that may change at run time
DYNAMIC = tuple(p.name for p in PARAMETERS if not p.read_only)
