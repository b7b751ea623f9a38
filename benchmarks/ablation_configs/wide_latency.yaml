# Issue 17 finding 8 arm: the `cell` preset of ur5_sim_bridge.envs.randomization with a wider
# actuation-latency range (0-25 ms, i.e. 0-6 physics substeps of 4.2 ms) than the cell's
# (4-17 ms, 1-4 substeps), so that the evaluated range lies inside the training range.
# Use: benchmarks/learning_success.py --randomize benchmarks/ablation_configs/wide_latency.yaml
randomization:
  object_mass_scale: [0.5, 2.0]
  object_friction_scale: [0.5, 1.5]
  object_size_scale: [0.9, 1.1]
  table_height_offset: [-0.01, 0.01]
  joint_offset: 0.01
  action_latency: [0.0, 0.025]
  object_position_noise: 0.002
  object_position_bias: 0.003
  camera_pose_error: [0.0, 0.0]
