# Node graph of the KLSAC ROS 2 suite.
#
# Read by the pure-Python bring-up (`bin/klsac-run klsac_ros bringup --profile NAME`) and by
# the launch files of src/klsac_ros/launch/ on a real ROS install, so both start the same
# nodes with the same parameters and topic names. Format: src/klsac_ros/klsac_ros/nodes_config.py.
# params_files are relative to this file. Precedence: node params_files < profile
# params_files < node parameters < profile parameters < command-line overrides
# (-o node.param:=value).
nodes:
  sim_node:
    package: ur5_sim_bridge
    executable: sim_node
    params_files: [sim_node.yaml]
  object_localizer:
    package: perception
    executable: object_localizer
    params_files: [perception.yaml]   # the perception package's workcell file (sim and real)
  policy_node:
    package: klsac_ros
    executable: policy_node
    params_files: [policy_node.yaml]

profiles:
  sim:
    description: >-
      Simulator standing in for the UR5 and the D435i, perception in the loop, lock-step
      (one control step per policy command).
    nodes: [sim_node, object_localizer, policy_node]
    parameters:
      sim_node: {lockstep: true, publish_camera: true}
      object_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: lockstep
        object_source: perception
        use_status: true
        input_timeout: 2.0
        object_wait: 1.0
        object_max_lag: 1.0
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
      sim_node: {lockstep: false, publish_camera: true, camera_period: 0.1}
      object_localizer: {use_sim_time: true}
      policy_node:
        use_sim_time: true
        mode: realtime
        decision_period: 0.0
        object_source: perception
        use_status: true
        object_max_lag: 1.0
  real:
    description: >-
      Real cell: the UR driver (ur_robot_driver) and realsense2_camera are started by
      launch/real.launch.py, not here; this profile adds perception and the policy.
    nodes: [object_localizer, policy_node]
    parameters:
      object_localizer: {input_reliability: best_effort}
      policy_node:
        mode: realtime
        object_source: perception
        use_status: false
        velocity_scale: 0.5
        min_trajectory_duration: 0.1
        sched_priority: 20            # SCHED_FIFO if permitted (p99 latency), else a warning
        workspace_min: [-0.9, -0.9, 0.005]
