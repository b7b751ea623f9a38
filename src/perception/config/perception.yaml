# Perception of the KLSAC workcell (paper Sec. 4.3): the simulated D435i of
# ur5_sim_bridge (EnvConfig defaults / src/ur5_sim_bridge/config/ur5_env.yaml) and the real
# cell share it. Only what this workcell sets; every other parameter keeps its default.
#   ros2 run perception object_localizer --ros-args --params-file src/perception/config/perception.yaml
# (installed: share/perception/config/perception.yaml). All parameters, their meaning and
# defaults: object_localizer.yaml next to this file.
/**:
  ros__parameters:
    base_frame: base_link
    aruco_dictionary: DICT_4X4_50
    object_marker_id: 1
    object_marker_size_m: 0.032
    object_size_m: 0.04
    object_centre_offset_m: 0.02        # report the cube centre (top face + 2 cm down)
    orientation_mode: yaw_only
    calibration_mode: marker
    calibration_marker_id: 0
    calibration_marker_size_m: 0.08
    calibration_marker_pose: [0.68, 0.11, 0.001, 0.0, 0.0, 0.0, 1.0]
    calibration_frames: 10
    # The simulator's true extrinsic (look_at (0.86, 0.11, 0.55) -> (0.52, 0.11, 0)), used
    # only with calibration_mode: fixed.
    camera_extrinsic: [0.86, 0.11, 0.55, -0.680183, -0.680183, 0.193265, 0.193265]
    sync_tolerance_s: 0.02
    stale_timeout_s: 2.0
