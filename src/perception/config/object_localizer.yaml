# object_localizer (perception package) - every parameter with its default.
#   ros2 run perception object_localizer --ros-args --params-file <this file>
# Poses are [x, y, z, qx, qy, qz, qw] in base_frame. Marker frame (OpenCV ArUco): origin at
# the marker centre, x right and y up in the printed marker, z out of the printed face.
/**:
  ros__parameters:
    # --- topics (realsense-ros defaults: rs_launch.py, align_depth.enable:=true) ---------
    color_topic: camera/camera/color/image_raw
    depth_topic: camera/camera/aligned_depth_to_color/image_raw
    camera_info_topic: camera/camera/color/camera_info
    pose_topic: klsac/object_pose
    marker_topic: klsac/object_marker
    base_frame: base_link
    # tf: base_frame -> camera_frame on /tf_static once calibrated (latched), base_frame ->
    # object_frame on /tf per detection. realsense-ros publishes camera_link ->
    # camera_color_frame -> camera_color_optical_frame itself (publish_tf, default true), and
    # a tf frame has one parent: run it with publish_tf:=false, or set camera_frame to a
    # frame of your own.
    publish_tf: true
    camera_frame: camera_color_optical_frame
    object_frame: klsac_cube
    # reliable = realsense-ros' default image QoS. best_effort matches any publisher but
    # drops many fragmented 640x480 frames; use it only for best-effort drivers.
    input_reliability: reliable
    input_queue_depth: 5

    # --- markers and object --------------------------------------------------------------
    aruco_dictionary: DICT_4X4_50
    corner_refinement: contour          # none | subpix | contour | apriltag
    object_marker_id: 1
    object_marker_size_m: 0.032         # black square of the marker on the cube's top face
    object_size_m: 0.04                 # cube edge (RViz marker)
    # The depth at the marker is the cube's TOP face. Reported point = that point moved this
    # far along the inward marker normal: 0.02 (half the cube) -> cube centre, 0 -> top face.
    object_centre_offset_m: 0.02
    orientation_mode: yaw_only          # yaw_only | full
    use_depth_normal: true

    # --- depth sampling ------------------------------------------------------------------
    depth_scale: 0.001                  # 16UC1 units -> metres (realsense-ros: mm)
    depth_min_m: 0.1
    depth_max_m: 5.0
    depth_min_valid_px: 12
    depth_shrink: 0.8

    # --- camera extrinsics ---------------------------------------------------------------
    calibration_mode: marker            # marker | fixed
    calibration_marker_id: 0
    calibration_marker_size_m: 0.08
    calibration_marker_pose: [0.68, 0.11, 0.001, 0.0, 0.0, 0.0, 1.0]   # measure on your cell
    calibration_frames: 10
    calibration_max_spread_m: 0.01
    camera_extrinsic: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]              # fixed mode only
    recalibrate: false                  # set true at run time to re-estimate
    recalibration_period_s: 0.0         # 0 = calibrate once and hold
    recalibrate_min_interval_s: 5.0     # refuse a recalibrate request sooner than this after the last

    # --- synchronisation and health ------------------------------------------------------
    sync_tolerance_s: 0.02
    sync_queue_size: 5
    stale_timeout_s: 1.0
    diagnostics_period_s: 1.0
    log_throttle_s: 10.0
    marker_lifetime_s: 0.5
