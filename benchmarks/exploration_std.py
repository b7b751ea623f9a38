"""The actor's exploration std under config/klsac.yaml (docs/learning.md, "What the cells
showed next"): mean pre-tanh std on the visited states after the BC pre-training from 30
demonstrations (seed 0) and after 60 more training episodes. Also the entropy estimate
``-E log pi`` against the target, the temperature, and how saturated the actions are: the
share of components with ``|tanh(mean)| > 0.95`` on the visited states and in the
demonstrations' executed actions (a tanh-Gaussian's entropy falls with saturation, so a
saturated policy cannot reach the target entropy and the automatic temperature grows).

Run::

    bin/klsac-run --exec .venv/bin/python benchmarks/exploration_std.py [--set actor.q_action=sample]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from learning_recipe import _config

from klsac_core.agent import KLSAC
from klsac_core.training import train
from ur5_sim_bridge.envs import UR5GraspEnv, make_demonstrator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--episodes", type=int, default=60)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = _config("config/klsac.yaml", ["agent.demo_episodes=30", "critic.workers=1", *args.set])
    env = UR5GraspEnv()
    agent = KLSAC(env.observation_space, env.action_space, cfg, seed=0)

    def report(when: str) -> None:
        obs = torch.as_tensor(agent._norm_obs(agent.buffer.obs[: len(agent.buffer)]), dtype=torch.float32)
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            mean, log_std = agent.actor(obs)
            _, logp = agent.actor.sample(obs, gen)
        sat = float((torch.tanh(mean).abs() > 0.95).float().mean())
        print(f"{when}: mean log std {float(log_std.mean()):.2f}, mean std {float(log_std.exp().mean()):.2f}, "
              f"entropy -E log pi {float(-logp.mean()):.2f} (target {agent.target_entropy:.1f}), "
              f"alpha {float(agent.alpha):.3f}, |tanh(mean)| > 0.95: {100 * sat:.0f} % of components", flush=True)

    train(env, agent, 0, seed=0, demonstrator=make_demonstrator(env))
    labels = np.asarray(agent._demo_action)
    print(f"demonstrations: the expert's |a| > 0.95 in {100 * float(np.mean(np.abs(labels) > 0.95)):.0f} % "
          "of components")
    report("after BC pretraining")
    train(env, agent, args.episodes, seed=100)
    report(f"after {args.episodes} episodes")


if __name__ == "__main__":
    main()
