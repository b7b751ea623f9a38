# KLSAC hyper-parameters (klsac_core.config.KLSACConfig) for the UR5 grasp envs
# (klsac/UR5Grasp-v0: 15-D obs, klsac/UR5GraspObstacles-v0: 21-D obs; 6-D action in [-1, 1];
# 20-step episodes; reward Eq. (26)/(27), e1/d up to ~500 per step). This is the learning
# configuration: KLSAC learns from scripted-expert demonstrations and keeps the
# demonstrated behaviour while its LS2BR critic trains. The paper's Table 2 settings are in
# config/klsac_paper.yaml. Every number below: benchmarks/results/learning_success*.md
# (deterministic evaluation on 100 held-out layouts; the ablation table is in
# docs/learning.md).
#
# What differs from the paper, and why:
#   * Demonstrations (agent.demo_episodes 400, demo_noise 0.1): before learning, the
#     scripted IK expert (ur5_sim_bridge.envs.ScriptedExpert; on a cell: teleoperated
#     episodes in a bag, trainer_node demo_bags) runs 400 episodes with Gaussian noise of
#     std 0.1 added to each executed action (DART): the executed transitions go into the
#     replay buffer and the LS2BR data, the expert's clean actions into a behaviour-cloning
#     store. They count in the budget (400 of the 2,000 episodes). Noise-free
#     demonstrations make a brittle policy (the clone drifts off the demonstrated states and
#     touches the table); the noise shows it how to recover.
#   * Behaviour cloning (actor.bc_pretrain_steps 8000, bc_weight 10): the actor is first
#     fitted to the demonstrations, then every actor step adds
#     10 * ||tanh(mean(s)) - a_E||^2 on demonstration states to Eq. (20).
#   * actor.q_normalize: the Eq. (20) term is divided by mean|min Q| (TD3+BC), so the
#     balance with the BC term does not depend on the reward scale. At bc_weight 1 the
#     critic's action gradient takes the policy away from what works (place success 95 % ->
#     41 % in 750 episodes): the LS2BR critic ranks candidate actions at chance
#     (benchmarks/results/critic_ranking.md); at 10 it keeps the demonstrated level.
#   * The actor's Q term through a known one-step model (actor.lookahead:
#     ur5_sim_bridge.envs.task:lookahead_model_contact): Eq. (20)'s min Q(s, a) becomes
#     reward_scale r^ + gamma c min Q(s^', tanh(mean(s^'))), taken at the reparameterised
#     sample a (q_action: sample, as the paper). The UR5's forward kinematics give the state
#     s^' the commanded joint step leads to, Eq. (26)/(27) its reward r^, and c the
#     probability that the step ends on no table or obstacle contact (a 2 mm smooth edge;
#     table and obstacles read from the state). Training only: the policy keeps its shape.
#     Why: the LS2BR critic cannot rank candidate actions at a state (no linear feature
#     class tried can, benchmarks/results/ablations/critic_features_std01.md), so its action
#     gradient wears the clone down; the kinematics know an action's immediate effect, the
#     critic values where it leads. Measured (docs/learning.md, 2026-12-20): from 100
#     demonstrations, 4 seeds, a 90 % clone -> 96.8-97.0 % at episodes 500-750 (cloning
#     alone 84-94 %, the Q term on (s, a) 43-72 %); from 400 (seed 0 of each task to
#     episode 1,600, the comparison's cells s0): grasp 100 % at every checkpoint from
#     episode 200 (before: 95-100 %, 98 % at the end), obstacles 96-100 %, 96 % at the end
#     (before: 92 %; benchmarks/results/comparison_learning/before_lookahead/). The model
#     assumes the UR5's kinematics and the gripper and obstacle sizes of
#     ur5_sim_bridge.envs (EnvConfig); for another arm set actor.lookahead: null.
#   * The exploration std (actor.entropy: gaussian, actor.init_std 0.1, q_action: sample;
#     since 2026-12-23, docs/learning.md "Session 2026-12-23"): the policy's actions
#     saturate the tanh, so its squashed entropy (-62 measured) can never reach the target
#     -|A| and auto-alpha rose 0.2 -> 0.46, widening the std (training episodes placed
#     95 % -> 35 %). The pre-tanh Gaussian's entropy meets the target at std 0.089; the std
#     starts at the demonstrations' noise (behaviour cloning fits the mean only). From 100
#     demonstrations, seeds 0-3: mean place success 99.5 / 98.5 / 97.0 / 94.8 % at
#     episodes 250 / 500 / 750 / 1,000 (q_action: mean before: 95.5 / 96.8 / 97.0 / 94.8 %),
#     training episodes placing 21-42 % at the end instead of 0-1 %. Seeds 0 and 2 still
#     erode late (91 / 91 % at 1,000 with 4-6 % table contacts).
#   * critic.window 6000: the whole-buffer solve (Eq. (19)) uses the demonstrations plus
#     the newest 6,000 transitions, so its cost stops growing with the buffer.
#   * Kept from the approach recipe without demonstrations (config/klsac_nodemo.yaml,
#     whose header gives each reason): gamma 0.7 (at 0.99 the
#     positive per-step reward makes a table contact cost ~100 steps of value and the
#     critic's gradient points away from the cube), a whole-buffer Eq. (19) solve every 50
#     updates, wide kernels on data-fitted state bounds (sigma 4, mu 1e-3), reward_scale
#     0.1, 10 actor steps per actor update.
#   * critic.workers 2: the two twin solves run on two threads (bit-identical to 1; a
#     benchmark that trains several seeds at once sets 1).
# Unknown keys or bad values raise ValueError naming the field. Every key is documented
# in src/klsac_core/klsac_core/config.py. How config/klsac.yaml, klsac_nodemo.yaml and
# klsac_paper.yaml came to be, with dates: docs/config_history.md.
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
    q_action: sample   # the Eq. (20) term at the reparameterised sample (Eq. (23)) ...
    lookahead: ur5_sim_bridge.envs.task:lookahead_model_contact  # ... through the kinematics (see above)
    lookahead_next: fixed
    entropy: gaussian  # the pre-tanh Gaussian's entropy in Eq. (20), the temperature and Eq. (14) (see above)
    init_std: 0.1      # every state starts at the demonstrations' noise (see above)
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
