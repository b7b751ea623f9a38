"""The actor's exploration std under config/klsac.yaml (docs/learning.md, "What the cells
showed next"): mean pre-tanh std on the visited states after the BC pre-training from 30
demonstrations (seed 0) and after 60 more training episodes.

Run::

    bin/klsac-run --exec .venv/bin/python benchmarks/exploration_std.py
"""

from __future__ import annotations

import torch

from klsac_core.agent import KLSAC
from klsac_core.config import config_from_dict, config_to_dict, load_config
from klsac_core.training import train
from ur5_sim_bridge.envs import UR5GraspEnv, make_demonstrator


def main() -> None:
    torch.set_num_threads(1)
    d = config_to_dict(load_config("config/klsac.yaml"))
    d["agent"]["demo_episodes"] = 30
    d["critic"]["workers"] = 1
    env = UR5GraspEnv()
    agent = KLSAC(env.observation_space, env.action_space, config_from_dict(d), seed=0)

    def std_now() -> tuple[float, float]:
        obs = torch.as_tensor(agent._norm_obs(agent.buffer.obs[: len(agent.buffer)]), dtype=torch.float32)
        with torch.no_grad():
            _, log_std = agent.actor(obs)
        return float(log_std.mean()), float(log_std.exp().mean())

    train(env, agent, 0, seed=0, demonstrator=make_demonstrator(env))
    print(f"after BC pretraining: mean log std {std_now()[0]:.2f}, mean std {std_now()[1]:.2f}", flush=True)
    train(env, agent, 60, seed=100)
    log_std, std = std_now()
    print(f"after 60 episodes: mean log std {log_std:.2f}, mean std {std:.2f}, alpha {float(agent.alpha):.3f}")


if __name__ == "__main__":
    main()
