# UR5 grasping environments (ur5_sim_bridge.envs.EnvConfig; load with load_env_config).
# Every key is an EnvConfig field (documented in envs/config.py); missing keys take the
# defaults, unknown keys are an error. Metres, radians, seconds; positions in the UR5
# base_link frame (robot base at the origin, z up, table top at table_top_z).

# --- episode and control (Section 4.1: 20 steps per episode) ---------------------------
max_episode_steps: 20
max_joint_step: 0.12            # rad per action unit; <= pi rad/s * substeps * physics_time_step
physics_time_step: 0.004166666666666667   # 1/240 s
substeps: 10                    # physics steps per control step (41.7 ms)
solver_iterations: 20           # pybullet constraint-solver iterations (default 50)
arm_torque_scale: 10.0          # x URDF efforts, so the arm tracks its targets
home_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # tool down above the table
terminate_on_collision: true
terminate_on_success: false

# --- reward, Eq. (26)/(27), Table 2 -----------------------------------------------------
e1: 10.0
e2: 10.0
e3: 1000.0                      # Eq. (27): on collisions in the obstacle task
e3_without_obstacles: false     # true: also on table contacts without obstacles (before 2026-12-13)
min_distance: 0.02              # distances truncated below at this value

# --- gripper (RG2-like, fingers gear-coupled) and grasp ----------------------------------
gripper_control: auto           # auto: the env closes/opens by itself; external: only command_gripper (sim_node gripper_mode io)
grasp_radius: 0.02              # closes when the gripper centre is this close to the cube centre
success_tolerance: 0.03         # cube centre within this of the target = success (and release)
gripper_open_width: 0.085
gripper_force: 40.0
gripper_speed: 0.5
grasp_substeps: 16
settle_substeps: 6
release_substeps: 16
finger_friction: 1.5
object_friction: 1.0
object_size: 0.04
object_mass: 0.05

# --- scene -----------------------------------------------------------------------------
table_top_z: 0.0
table_half_extent: 1.3
object_region: [[0.36, 0.58], [-0.04, 0.26]]    # [[x_min, x_max], [y_min, y_max]]
target_region: [[0.36, 0.58], [-0.04, 0.26]]
min_object_target_distance: 0.12
obstacle_size: [0.05, 0.05, 0.07]
obstacle_region: [[0.33, 0.62], [-0.08, 0.30]]
obstacle_clearance: 0.09
obstacle_min_object_target_distance: 0.2
obstacle_jitter: 0.02

# --- simulated RealSense D435i (colour + aligned depth) ---------------------------------
camera_width: 640
camera_height: 480
camera_fov_y_deg: 42.5          # fx = fy = 617 px at 640x480
camera_eye: [0.86, 0.11, 0.55]
camera_target: [0.52, 0.11, 0.0]
camera_up: [0.0, 0.0, 1.0]
camera_near: 0.1
camera_far: 4.0
render_in_step: false           # true: every step() also renders (info["rgbd"])

# --- ArUco markers (Section 4.3 calibration) --------------------------------------------
aruco_dictionary: DICT_4X4_50
object_marker_id: 1
object_marker_size: 0.032       # black square on the cube's 4 cm top face
calibration_marker_id: 0
calibration_marker_size: 0.08
calibration_marker_position: [0.68, 0.11, 0.001]   # centre of the marker face
calibration_marker_yaw: 0.0     # marker x axis = base_link x
