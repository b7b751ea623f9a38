# The approach recipe WITHOUT demonstrations, kept to reproduce the runs that used it
# (benchmarks/results/learning_recipe*.md, critic_gradient.md; when it was the default:
# docs/config_history.md). KLSAC hyper-parameters (klsac_core.config.KLSACConfig) for the
# UR5 grasp envs
# (klsac/UR5Grasp-v0: 15-D obs, klsac/UR5GraspObstacles-v0: 21-D obs; 6-D action in [-1, 1];
# 20-step episodes; reward e1/d up to ~1000 per step). This is the recipe that learns to
# approach the cube (tests/ros_training/test_learning.py, docs/benchmark.md); the paper's
# Table 2 settings are in config/klsac_paper.yaml. What differs from them, and why
# (benchmarks/results/critic_gradient.md, measured on the early random data):
#   * gamma 0.7, not 0.99. Every step pays a positive e1/d + e2/d, so at 0.99 a table
#     contact forfeits ~100 steps of bootstrapped reward and the soft Q-function of the
#     random data policy points *away* from the cube (it lies on the table). At 0.5 the
#     actor dives into the table; 0.7 approaches and learns to stop short of it.
#   * critic.data buffer: Eq. (19) over the whole replay buffer every 50 updates, not one
#     256-sample batch per update; a single batch fit ranks held-out returns poorly
#     (benchmarks/results/critic_quality.md).
#   * wide kernels on data-fitted state bounds (sigma 4, mu 1e-3: ~650 atoms on the grasp
#     task). The declared bounds span the arm's whole reach, so a 20-step trajectory moves
#     a few hundredths of the normalised range; narrow kernels cannot fit even the one-step
#     reward gradient.
#   * reward_scale 0.1 keeps the Q-term of the actor loss commensurate with alpha log pi at
#     gamma 0.7 (at 1e-3 the entropy term dominates and the actor stays at its initialisation).
#   * 10 actor steps per 10 critic updates (one per env step on average, like SAC) instead
#     of one.
# Unknown keys or bad values raise ValueError naming the field. Every key is documented
# in src/klsac_core/README.md.
klsac:
  kernel:
    sigma: 4.0         # Gaussian width on the [-1,1]-normalised (state, action) vector, Eq. (7)
    mu: 1.0e-3         # ALD threshold: a sample joins when psi > mu (Algorithm 1)
    max_size: 1000
    jitter: 1.0e-8
    dictionary: grow   # "once" = paper (build after warm-up); "grow" = keep adding atoms
    grow_interval: 200 # env steps between growth passes (10 episodes)
  critic:
    gamma: 0.7         # Table 2 has 0.99: see above
    ridge: 1.0e-3      # lambda in A + lambda I
    form: fixed_point  # Eq. (19) w* = A^-1 b; "target" = regression on r + gamma V(s', w_bar)
    data: buffer       # Eq. (19) over every stored transition; "batch" = one batch per solve (Algorithm 2)
    batch_size: 256    # Table 2 (used by data: batch)
    n_action_samples: 1
    tau: 0.05          # target weights: w_bar <- (1 - tau) w_bar + tau w*
    reward_scale: 0.1
    buffer_solve_interval: 50  # updates between whole-buffer solves
    chunk_size: 4096
    actor_weights: target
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
  buffer:
    capacity: 200000
  agent:
    warmup_steps: 1000     # 50 episodes with the initial policy before the dictionary is built
    warmup_policy: initial # Algorithm 2 line 1
    update_every: 1
    obs_bound_margin: 0.1
    obs_bounds: data       # fit every state bound on the warm-up data ("declared": the env's bounds)
