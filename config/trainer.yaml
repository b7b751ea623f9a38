# Training over topics: `bin/klsac-run klsac_ros trainer_node --ros-args -p config_file:=config/trainer.yaml`
#
# klsac:   every hyper-parameter of Algorithm 2, the klsac_core.config.KLSACConfig dataclasses
#          of in-process training (klsac_core.training.train); documented in
#          src/klsac_core/klsac_core/config.py. Unknown keys are errors.
# trainer: the node's schedule, klsac_ros.training.config.TrainerConfig
#          (src/klsac_ros/klsac_ros/training/config.py).
#
# ROS parameters of trainer_node only name files and resources (config_file, overrides,
# checkpoint_dir, resume, workers, env_config, obstacles, torch_threads, blas_threads).
# The klsac: section is config/klsac.yaml's learning configuration (a test keeps the two
# equal; its header says what and why); the paper's Table 2 settings are in
# config/klsac_paper.yaml. Demonstrations come from the trainer_node parameter demo_bags
# (rosbag2 bags of demonstration episodes; without one the trainer warns and trains
# without demonstrations).
klsac:
  kernel:
    sigma: 4.0         # Gaussian width on the [-1,1]-normalised (state, action) vector, Eq. (7)
    mu: 1.0e-3         # ALD threshold: a sample joins when psi > mu (Algorithm 1)
    max_size: 1000
    jitter: 1.0e-8
    dictionary: grow   # "once" = paper (build after warm-up); "grow" = keep adding atoms
    grow_interval: 200 # env steps between growth passes (10 episodes)
    action_scale: 1.0  # kernel input concat(s, action_scale * a); 1 = the paper
  critic:
    gamma: 0.7         # Table 2 has 0.99: see above
    ridge: 1.0e-3      # lambda in A + lambda I
    form: fixed_point  # Eq. (19) w* = A^-1 b; "target" = regression on r + gamma V(s', w_bar)
    data: buffer       # Eq. (19) over the stored transitions; "batch" = one batch per solve (Algorithm 2)
    batch_size: 256    # Table 2 (used by data: batch)
    n_action_samples: 1
    tau: 0.05          # target weights: w_bar <- (1 - tau) w_bar + tau w*
    reward_scale: 0.1
    buffer_solve_interval: 50  # updates between whole-buffer solves
    chunk_size: 4096
    actor_weights: target
    window: 6000       # demonstrations + the newest 6,000 transitions per solve (null: all)
    workers: 2         # threads of a solve (the twins side by side; same result for any value)
  actor:
    hidden_sizes: [128, 256, 256]  # Table 1
    lr: 3.0e-4
    batch_size: 256
    update_delay: 10   # Table 2: actor update delay d ...
    delay_unit: updates
    gradient_steps: 10 # ... with 10 steps each time
    alpha: 0.2
    auto_alpha: true   # target entropy -|A| = -6
    alpha_lr: 3.0e-4
    grad_clip: null
    log_std_min: -5.0
    log_std_max: 2.0
    q_weight: 1.0      # Eq. (20) term ...
    q_normalize: true  # ... divided by mean|min Q| (TD3+BC)
    bc_weight: 10.0    # + 10 ||tanh(mean(s)) - a_E||^2 on demonstration states
    bc_pretrain_steps: 8000  # behaviour cloning alone before the first critic solve
    bc_pretrain_lr: 1.0e-3
  buffer:
    capacity: 200000
  agent:
    warmup_steps: 1000     # the dictionary is built once this many transitions are stored (the demonstrations)
    warmup_policy: initial # Algorithm 2 line 1
    update_every: 1
    obs_bound_margin: 0.1
    obs_bounds: data       # fit every state bound on the warm-up data ("declared": the env's bounds)
    demo_episodes: 400     # scripted-expert (or bag) demonstration episodes before learning
    demo_noise: 0.1        # DART: std of the noise on the executed demonstration actions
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
