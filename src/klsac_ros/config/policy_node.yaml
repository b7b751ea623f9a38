# Parameters of `klsac_ros policy_node`, documented in src/klsac_ros/klsac_ros/params.py.
/**:
  ros__parameters:
    checkpoint: ""                    # klsac_core checkpoint directory (required)
    signing_key_file: ""              # only checkpoints signed with this key load ("" = off)
    deterministic: true
    seed: 0
    torch_threads: 1
    sched_priority: 0                 # >0: SCHED_FIFO (real-time) priority, needs CAP_SYS_NICE
    env_config: ""                    # must match the simulator's / the training env's
    extra_joints: ""                  # e.g. "finger_joint": names /joint_states may carry besides the UR joints
    mode: realtime                    # realtime | lockstep
    decision_period: 0.1              # realtime: seconds between decisions
    input_timeout: 0.5                # watchdog [s]
    object_max_lag: 0.5               # perception pose may lag the joint state this much [s]
    object_wait: 0.0                  # wait for a pose of the state's own stamp first [s]
    object_hold: 0.0                  # act on the last pose this long when the marker is hidden [s] (0: off)
    held_object: true                 # grasped + marker hidden: the object moves with the gripper
    grasp_source: auto                # status (sim) | io_states (cell: the gripper output) | auto (by use_status)
    grasp_wait: 1.0                   # real time: hold the state at which the gripper closes until it reports closed [s]
    io_states_topic: io_and_status_controller/io_states
    gripper_io_fun: 1                 # the gripper's output, as gripper_node.yaml sets it (PIN_TOOL_DOUT0)
    gripper_io_pin: 16
    gripper_close_state: 1.0
    object_source: perception         # perception | ground_truth
    gripper_source: fk                # fk | tcp_pose | camera (a model with observe_camera_gripper needs camera)
    use_status: false                 # real robot: there is no /klsac/task/status
    joint_states_topic: joint_states
    tcp_pose_topic: tcp_pose_broadcaster/pose
    gripper_pose_topic: klsac/gripper_pose   # camera: the gripper marker's localizer
    # gripper_marker_offset: [x, y, z]   # camera: gripper centre in the marker pose's frame [m] (unset: env_config's mount)
    object_pose_topic: klsac/object_pose
    ground_truth_topic: klsac/sim/object_pose
    target_topic: klsac/task/target_pose
    obstacles_topic: klsac/task/obstacles
    status_topic: klsac/task/status
    command_interface: trajectory     # trajectory | forward_position | none
    trajectory_topic: scaled_joint_trajectory_controller/joint_trajectory
    forward_topic: forward_position_controller/commands
    forward_rate: 125.0               # real time: velocity-limited setpoints per second (0: one per decision)
    command_topic: klsac/policy/command
    dry_run: false
    managed: false                    # true: lifecycle node (configure, activate = arm); see params.py
    velocity_limit: 3.141592653589793
    velocity_scale: 1.0
    min_trajectory_duration: 0.0
    workspace_min: [-1.0, -1.0, -0.05]
    workspace_max: [1.0, 1.0, 1.2]
    log_throttle: 5.0
