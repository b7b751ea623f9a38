# KLSAC with the paper's Table 2 settings (gamma 0.99, batch-mode critic of Algorithm 2,
# actor update delay 10) and this repository's first kernel/reward scaling (sigma 1.5,
# mu 0.2, reward_scale 1e-3; its history: docs/config_history.md). Kept for reproduction:
# on klsac/UR5Grasp-v0 it does not learn to approach the cube
# (benchmarks/results/critic_gradient.md: the critic's action gradient points away from
# it). config/klsac_nodemo.yaml is the recipe that does without demonstrations;
# config/klsac.yaml learns the whole task from demonstrations. Unknown keys or bad values
# raise ValueError naming the field; every key: src/klsac_core/README.md.
klsac:
  kernel:
    # Gaussian width on the [-1,1]-normalised (state, action) vector (21-D / 27-D here).
    # Points spread over the whole box are ~sqrt(D * 2/3) ~ 3.7-4.2 apart; grasp
    # trajectories from a fixed start pose are much more concentrated, so a width well
    # below that gives a few hundred atoms; max_size caps the dictionary at 1000.
    sigma: 1.5
    mu: 0.2            # ALD threshold: a sample joins when psi > mu (Algorithm 1)
    max_size: 1000
    jitter: 1.0e-8
    dictionary: grow   # "once" = paper (build after warm-up); "grow" = keep adding atoms
    grow_interval: 200 # env steps between growth passes (10 episodes)
  critic:
    gamma: 0.99        # Table 2
    ridge: 1.0e-3      # lambda in A + lambda I
    form: fixed_point  # Eq. (19) w* = A^-1 b; "target" = regression on r + gamma V(s', w_bar)
    data: batch        # one batch per solve (Algorithm 2); "buffer" = whole replay buffer
    batch_size: 256    # Table 2
    n_action_samples: 1
    tau: 0.05          # target weights: w_bar <- (1 - tau) w_bar + tau w*
    reward_scale: 1.0e-3  # 1000/step -> 1/step: keeps Q, alpha * log pi and lambda commensurate
    buffer_solve_interval: 10
    chunk_size: 4096
    actor_weights: target
  actor:
    hidden_sizes: [128, 256, 256]  # Table 1
    lr: 3.0e-4
    batch_size: 256
    update_delay: 10   # Table 2: actor update delay d
    delay_unit: updates
    gradient_steps: 1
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
    obs_bounds: declared   # declared | data (fit every state bound on the warm-up data)
