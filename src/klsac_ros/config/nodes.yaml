# Node graph of the KLSAC ROS 2 suite.
#
# Read by the pure-Python bring-up (`bin/klsac-run klsac_ros bringup --profile NAME`) and by
# the launch files of src/klsac_ros/launch/ on a real ROS install, so both start the same
# nodes with the same parameters and topic names. Format: src/klsac_ros/klsac_ros/nodes_config.py.
# Each node's parameter file lives in (and is installed from) the package that owns the node:
# package://PKG/config/FILE is src/PKG/config/FILE in the repository and
# share/PKG/config/FILE on an installed system (a plain name is relative to this file).
# Precedence: node params_files < profile params_files < node parameters < profile
# parameters < command-line overrides (-o node.param:=value).
nodes:
  sim_node:
    package: ur5_sim_bridge
    executable: sim_node
    params_files: [package://ur5_sim_bridge/config/sim_node.yaml]
  object_localizer:
    package: perception
    executable: object_localizer
    params_files: [package://perception/config/perception.yaml]   # the workcell file (sim and real)
  gripper_localizer:                  # the gripper's marker (EnvConfig.observe_camera_gripper): a second localiser
    package: perception
    executable: object_localizer
    name: gripper_localizer
    params_files: [package://perception/config/perception.yaml]
    parameters:
      object_marker_id: 3               # EnvConfig.gripper_marker_id / gripper_marker_size
      object_marker_size_m: 0.03
      object_centre_offset_m: 0.0       # the marker's own frame: policy_node adds gripper_marker_offset
      orientation_mode: full
      pose_topic: klsac/gripper_pose
      marker_topic: klsac/gripper_marker
      publish_tf: false                 # object_localizer publishes the camera's extrinsic
  policy_node:
    package: klsac_ros
    executable: policy_node
    params_files: [package://klsac_ros/config/policy_node.yaml]
  target_node:                        # the place targets on a cell (the simulator publishes its own)
    package: klsac_ros
    executable: target_node
    parameters: {targets: [0.45, -0.15, 0.02]}
  gripper_node:                       # the gripper through the driver's set_io, by the simulator's grasp rule
    package: klsac_ros
    executable: gripper_node
    params_files: [package://klsac_ros/config/gripper_node.yaml]

  # --- training over topics (klsac_ros.training): one trainer, acting workers w0, w1, each a
  # sim_node + policy_node pair in its own namespace. Their topic and service names are
  # relative, so the namespace moves them; /clock is remapped to the worker's simulator
  # (klsac_ros.training.graph.worker_remappings; a test keeps these equal to it); weights,
  # progress and /diagnostics stay global.
  trainer_node:
    package: klsac_ros
    executable: trainer_node
    parameters: {config_file: config/trainer.yaml, checkpoint_dir: runs/trainer, workers: [w0]}
  sim_w0:
    package: ur5_sim_bridge
    executable: sim_node
    params_files: [package://ur5_sim_bridge/config/sim_node.yaml]
    parameters: {lockstep: true, publish_camera: false, seed: 0}
    remappings: {__ns: /w0, /clock: /w0/clock}
  policy_w0:
    package: klsac_ros
    executable: policy_node
    params_files: [package://klsac_ros/config/policy_node.yaml]
    parameters:
      training: true
      mode: lockstep
      object_source: ground_truth
      use_status: true
      use_sim_time: true
      input_timeout: 5.0
      deterministic: false
      seed: 0
      episode_seed: 0
    remappings: {__ns: /w0, /clock: /w0/clock}
  sim_w1:
    package: ur5_sim_bridge
    executable: sim_node
    params_files: [package://ur5_sim_bridge/config/sim_node.yaml]
    parameters: {lockstep: true, publish_camera: false, seed: 100}
    remappings: {__ns: /w1, /clock: /w1/clock}
  policy_w1:
    package: klsac_ros
    executable: policy_node
    params_files: [package://klsac_ros/config/policy_node.yaml]
    parameters:
      training: true
      mode: lockstep
      object_source: ground_truth
      use_status: true
      use_sim_time: true
      input_timeout: 5.0
      deterministic: false
      seed: 1
      episode_seed: 100
    remappings: {__ns: /w1, /clock: /w1/clock}

profiles:
  sim:
    description: >-
      Simulator standing in for the UR5 and the D435i, perception in the loop, lock-step
      (one control step per policy command).
    nodes: [sim_node, object_localizer, policy_node]
    parameters:
      sim_node: {lockstep: true, publish_camera: true,
                 camera_frame_prefix: sim_camera}   # object_localizer publishes camera_color_optical_frame
      object_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: lockstep
        object_source: perception
        use_status: true
        input_timeout: 2.0
        object_wait: 1.0
        object_max_lag: 1.0
        # the gripper hides the cube's marker when it is near it: act on the last pose (the
        # cube only moves when pushed or grasped) instead of stopping the episode
        object_hold: 30.0
  sim_camera_gripper:
    description: >-
      The sim profile for a policy whose state has the gripper centre the camera sees
      (EnvConfig.observe_camera_gripper): a second object_localizer on the gripper's marker,
      policy_node on gripper_source camera. sim_node renders the marker only with an
      env_config that sets observe_camera_gripper (the demo writes it from the model).
    nodes: [sim_node, object_localizer, gripper_localizer, policy_node]
    parameters:
      sim_node: {lockstep: true, publish_camera: true,
                 camera_frame_prefix: sim_camera}   # object_localizer publishes camera_color_optical_frame
      object_localizer: {use_sim_time: true}
      gripper_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: lockstep
        object_source: perception
        gripper_source: camera
        use_status: true
        input_timeout: 2.0
        object_wait: 1.0
        object_max_lag: 1.0
        object_hold: 30.0
  sim_ground_truth:
    description: >-
      Simulator without camera; the policy uses the ground-truth object pose. Lock-step: the
      same episodes as an in-process evaluation of the checkpoint.
    nodes: [sim_node, policy_node]
    parameters:
      sim_node: {lockstep: true, publish_camera: false}
      policy_node:
        use_sim_time: true
        mode: lockstep
        object_source: ground_truth
        use_status: true
        input_timeout: 1.0
  sim_realtime:
    description: >-
      Simulator in real time (24 Hz control), perception in the loop; the policy decides
      on every /joint_states message.
    nodes: [sim_node, object_localizer, policy_node]
    parameters:
      sim_node: {lockstep: false, publish_camera: true, camera_period: 0.1,
                 camera_frame_prefix: sim_camera}   # object_localizer publishes camera_color_optical_frame
      object_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: realtime
        decision_period: 0.0
        object_source: perception
        use_status: true
        object_max_lag: 1.0
        # the gripper hides the cube's marker when it is near it: act on the last pose (the
        # cube only moves when pushed or grasped) instead of stopping the episode
        object_hold: 30.0
  real:
    description: >-
      Real cell: the UR driver (ur_robot_driver) and realsense2_camera are started by
      launch/real.launch.py, not here; this profile adds perception and the policy.
    nodes: [object_localizer, policy_node, target_node, gripper_node]
    parameters:
      object_localizer: {input_reliability: reliable}   # realsense-ros publishes images reliable (SYSTEM_DEFAULT image_qos); see perception/config/object_localizer.yaml
      policy_node:
        mode: realtime
        object_source: perception
        use_status: false
        # the gripper hides the cube's marker when it is near it: act on the last pose (the
        # cube only moves when pushed or grasped) instead of stopping the episode
        object_hold: 30.0               # (found by tests/ros/test_cell_episode.py: 0 stops at the cube)
        velocity_scale: 0.5
        min_trajectory_duration: 0.1
        sched_priority: 20            # SCHED_FIFO if permitted (p99 latency), else a warning
        workspace_min: [-0.9, -0.9, 0.005]
  real_camera_gripper:
    description: >-
      The real profile for a model whose state has the gripper centre the camera sees
      (EnvConfig.observe_camera_gripper): a second object_localizer on the gripper's marker
      (print ArUco DICT_4X4_50 id 3, 30 mm, on a bracket; set env_config's
      gripper_marker_mount, or policy_node's gripper_marker_offset, to the measured mount).
    nodes: [object_localizer, gripper_localizer, policy_node, target_node, gripper_node]
    parameters:
      object_localizer: {input_reliability: reliable}
      gripper_localizer: {input_reliability: reliable}
      policy_node:
        mode: realtime
        object_source: perception
        gripper_source: camera
        use_status: false
        object_hold: 30.0
        velocity_scale: 0.5
        min_trajectory_duration: 0.1
        sched_priority: 20
        workspace_min: [-0.9, -0.9, 0.005]
  sim_io:
    description: >-
      The simulator in real time with the gripper on I/O, as on a cell: sim_node closes and
      opens it only when /io_and_status_controller/set_io sets the tool output
      (gripper_mode io), and gripper_node calls set_io by the grasp rule; perception in the
      loop. The sim_realtime graph plus gripper_node.
    nodes: [sim_node, object_localizer, policy_node, gripper_node]
    parameters:
      sim_node: {lockstep: false, publish_camera: true, camera_period: 0.1, gripper_mode: io,
                 camera_frame_prefix: sim_camera}   # object_localizer publishes camera_color_optical_frame
      object_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: realtime
        decision_period: 0.0
        object_source: perception
        use_status: true
        object_max_lag: 1.0
        # the gripper hides the cube's marker when it is near it: act on the last pose (the
        # cube only moves when pushed or grasped) instead of stopping the episode
        object_hold: 30.0
      gripper_node: {use_sim_time: true}
  train:
    description: >-
      Training over topics: trainer_node plus one acting worker (/w0: sim_node + policy_node
      in training mode, lock-step, ground-truth object). Checkpoints in runs/trainer; a
      restart resumes from the newest one.
    nodes: [trainer_node, sim_w0, policy_w0]
  train_2workers:
    description: >-
      Training over topics with two acting workers (/w0, /w1) feeding one trainer.
    nodes: [trainer_node, sim_w0, policy_w0, sim_w1, policy_w1]
    parameters:
      trainer_node: {workers: [w0, w1]}
