# CI-sized comparison (tests/bench): 1 seed, a few episodes, both tasks, every algorithm.
bench:
  name: ur5_tiny
  runs_dir: runs/bench/ur5_tiny
  env_imports: [ur5_sim_bridge.envs]
  tasks:
    - {name: grasp, env_id: klsac/UR5Grasp-v0, label: "Grasping without obstacles"}
    - {name: grasp_obstacles, env_id: klsac/UR5GraspObstacles-v0, label: "Grasping with obstacles"}
  seeds: [0]
  episodes: 6
  episode_steps: 20
  reference_episodes: 3
  checkpoints: [3]
  window: {before: 2, after: 2}            # episodes 1..4
  checkpoint_every: 3
  workers: null                              # all cores (spawned workers)
  torch_threads: 1
  plot_smooth: 2
  transfer: {enabled: true, episodes: 1, source: perception,
             perception: {width: 320, height: 240}}   # smaller frames: CI time
  algorithms:
    klsac: {kind: klsac, label: KLSAC, kwargs: {agent: {warmup_steps: 100}, kernel: {max_size: 64}}}
    sac: {kind: sb3, sb3_class: SAC, label: SAC, kwargs: {learning_starts: 100}}
    td3: {kind: sb3, sb3_class: TD3, label: TD3, kwargs: {learning_starts: 100}}
    ddpg: {kind: sb3, sb3_class: DDPG, label: DDPG, kwargs: {learning_starts: 100}}
    sac_utd10: {kind: sb3, sb3_class: SAC, label: SAC (UTD 10), kwargs: {learning_starts: 100, gradient_steps: 10}}
    bmpo: {kind: placeholder, label: BMPO, note: "not in stable-baselines3; not run"}
    expert: {kind: expert, label: Scripted expert}
    random: {kind: random, label: Uniform random}
