# Defaults of the bag tools: `python -m klsac_ros.bag {record,play} ...` (flags override).
# Field meanings: src/klsac_ros/klsac_ros/bag/options.py (RecordOptions, PlayOptions).
record:
  # Recorded once they appear (the graph is polled every poll_period s).
  topics:
    - /joint_states
    - /forward_position_controller/commands
    - /scaled_joint_trajectory_controller/joint_trajectory
    - /klsac/policy/command          # klsac_interfaces/JointIncrement
    - /klsac/object_pose             # perception
    - /klsac/sim/object_pose         # simulator ground truth
    - /klsac/task/target_pose
    - /klsac/task/obstacles
    - /klsac/task/status             # klsac_interfaces/TaskStatus
    - /klsac/transitions             # klsac_interfaces/Transition
    - /tcp_pose_broadcaster/pose
    - /speed_scaling_state_broadcaster/speed_scaling
  # Also: the KLSAC topics of namespaced workers (/w0/klsac/transitions, ...).
  regex: ^/[^/]+/klsac/(transitions|policy/command|task/status)$
  # Added with --cameras (realsense-ros D435i names).
  camera_topics:
    - /camera/camera/color/image_raw
    - /camera/camera/color/camera_info
    - /camera/camera/aligned_depth_to_color/image_raw
    - /camera/camera/aligned_depth_to_color/camera_info
  storage: mcap          # mcap | sqlite3
  compression: none      # MCAP chunks: none | zstd | lz4
  chunk_size: 786432     # bytes per MCAP chunk (rosbag2_storage_mcap's default)
  flush_period: 1.0      # s: chunk close + file flush; a crash loses at most this much
  poll_period: 0.5       # s between graph polls for late topics
  qos_depth: 100
play:
  rate: 1.0
  start_offset: 0.0
  loop: false
  clock_rate: 0.0        # Hz; 0 = no /clock
  delay: 0.0
  wait_for_subscribers: 0.0
  qos_depth: 100
train:                   # python -m klsac_ros.bag train (offline KLSAC, no env)
  steps: 2000            # actor steps (regularised) / KLSAC.update calls (bc_weight: 0)
  seed: 0
  eval_episodes: 0       # > 0: evaluate the result and a random policy in simulation
  # Actor objective: -q_weight * Q/mean|Q| + bc_weight * |pi(s) - a_data|^2 against the
  # LS2BR critic (re-solved every critic_every steps); bc_weight: 0 = pure KLSAC updates.
  bc_weight: 1.0
  q_weight: 0.1
  critic_every: 4
  klsac_overrides: {}
