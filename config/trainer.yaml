# Training over topics: `bin/klsac-run klsac_ros trainer_node --ros-args -p config_file:=config/trainer.yaml`
#
# klsac_file: the learning configuration (every hyper-parameter of Algorithm 2, the
#          klsac_core.config.KLSACConfig dataclasses), relative to this file: the same file
#          in-process training reads (config/klsac.yaml), so the two cannot drift apart.
# klsac:   optional overrides on top of klsac_file ({section: {field: value}}), or, without
#          klsac_file, the whole configuration. Unknown keys are errors.
# trainer: the node's schedule, klsac_ros.training.config.TrainerConfig
#          (src/klsac_ros/klsac_ros/training/config.py).
#
# ROS parameters of trainer_node only name files and resources (config_file, overrides,
# checkpoint_dir, resume, workers, env_config, obstacles, torch_threads, blas_threads).
# Train over topics with the paper's Table 2 settings: klsac_file: klsac_paper.yaml.
# Demonstrations come from the trainer_node parameter demo_bags (rosbag2 bags of
# demonstration episodes; without one the trainer warns and trains without them).
klsac_file: klsac.yaml
trainer:
  mode: async             # async | lockstep (one worker, bit-for-bit the in-process reference)
  seed: 0                 # KLSAC(..., seed=)
  max_backlog: 200        # async: above this queue length store without updating (null: never)
  drain_batch: 1000
  max_transitions: null   # stop updating after this many transitions (null: never)
  checkpoint_interval: 30.0   # seconds; a restart loses at most this much (+ downtime)
  checkpoint_keep: 2
  weights_min_interval: 0.0   # seconds between weights messages (0: every new version)
  diagnostics_period: 1.0
  stats_window: 20        # episodes in the running return / success-rate means
  progress_period: 0.5
