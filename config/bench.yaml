# Comparison benchmark of Section 4.2 (Tables 3-4, Figs. 2-5): KLSAC vs SAC, TD3, DDPG.
#   python -m klsac_bench run --config config/bench.yaml --out benchmarks/results/comparison
# Every key is documented in src/klsac_bench/klsac_bench/config.py and docs/benchmark.md.
bench:
  name: ur5_comparison
  runs_dir: runs/bench/ur5_comparison        # logs + checkpoints (large, git-ignored)
  env_imports: [ur5_sim_bridge.envs]         # registers the klsac/UR5* ids
  tasks:
    # e3_without_obstacles: true = e3 on table contacts, the env default when
    # benchmarks/results/comparison was run (now off: Eq. (26) has no penalty term).
    - {name: grasp, env_id: klsac/UR5Grasp-v0, label: "Grasping without obstacles (Table 3)",
       kwargs: {config: {e3_without_obstacles: true}}}
    - {name: grasp_obstacles, env_id: klsac/UR5GraspObstacles-v0,
       label: "Grasping with obstacle avoidance (Table 4)"}
  seeds: [0, 1, 2, 3, 4]                     # the same for every algorithm
  episodes: 2010                             # training episodes per run (covers the 2000 window)
  episode_steps: 20                          # Section 4.1
  reference_episodes: 100                    # expert / random rows (stationary)
  checkpoints: [500, 1000, 2000, 12000]      # 12000 needs episodes >= 12010
  window: {before: 10, after: 10}            # episodes E-10 .. E+9 (20 around E)
  std_ddof: 0
  checkpoint_every: 100                      # episodes between model checkpoints
  workers: null                              # null = available cores
  torch_threads: 1
  plot_smooth: 50
  transfer:
    enabled: true
    episodes: 20
    source: perception                       # ground_truth to test the plumbing
  algorithms:                                # table column order
    klsac:
      kind: klsac
      label: KLSAC
      # {} = the KLSACConfig dataclass defaults (kernel sigma 1.0, mu 0.1, reward_scale 1.0),
      # which is what benchmarks/results/comparison was run with. config/klsac_paper.yaml
      # differs (sigma 1.5, mu 0.2, reward_scale 1e-3), and config/klsac.yaml is the recipe
      # that learns to approach (gamma 0.7, buffer critic, sigma 4 on data bounds); to
      # benchmark one, set kwargs: {config_file: config/klsac.yaml} (other keys: overrides
      # in its layout).
      kwargs: {}
    sac:
      kind: sb3
      sb3_class: SAC
      label: SAC
      kwargs: {}                             # SB3 defaults, as in the paper
    td3:
      kind: sb3
      sb3_class: TD3
      label: TD3
      kwargs: {}                             # SB3 defaults (note: no action noise)
    ddpg:
      kind: sb3
      sb3_class: DDPG
      label: DDPG
      kwargs: {}
    sac_utd10:
      kind: sb3
      sb3_class: SAC
      label: SAC (UTD 10)
      kwargs: {gradient_steps: 10}           # high update-to-data ratio, otherwise defaults
      note: "SAC with 10 gradient steps per env step (stronger, costlier baseline; not in the paper)."
    bmpo:
      kind: placeholder
      label: BMPO
      note: "Bidirectional model-based policy optimisation (Lai et al. 2020) is not in stable-baselines3; not run, no numbers are reported."
    expert:
      kind: expert
      label: Scripted expert
    random:
      kind: random
      label: Uniform random
