"""SB3 SAC with the training aids of the KLSAC learning configuration, for a side-by-side run
in ``benchmarks/learning_success.py --algo sac``.

The aids are the ones ``config/klsac.yaml`` gives KLSAC, applied the same way:

* the same demonstrations (``klsac_core.training.demonstrate``: the scripted expert with
  DART noise ``agent.demo_noise``, ``agent.demo_episodes`` episodes, the executed
  transitions into SAC's replay buffer, the clean expert actions into a BC store);
* behaviour-cloning pre-training of SAC's actor (``actor.bc_pretrain_steps`` Adam steps at
  ``actor.bc_pretrain_lr`` on ``mean ||tanh(mean(s)) - a_E||^2``, batch ``actor.batch_size``);
* the actor loss ``q_weight (alpha log pi - min Q) / mean|min Q| + bc_weight * BC`` of
  ``KLSAC._actor_step`` (``actor.q_normalize`` / ``q_weight`` / ``bc_weight``).

Everything else is SB3's SAC with its defaults (as the paper ran its baselines): networks,
learning rates, gamma 0.99, tau 0.005, automatic entropy tuning, one gradient step per env
step; ``learning_starts`` is 0 because the buffer starts with the demonstrations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

__all__ = ["AidedSAC", "DemoSink"]


class DemoSink:
    """What ``klsac_core.training.demonstrate`` writes into: SAC's replay buffer + a BC store."""

    def __init__(self, model: SAC, seed: int) -> None:
        self.model = model
        self.seed = seed
        self.env_steps = 0
        self.obs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def add_demonstration(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                          terminated: bool, truncated: bool, expert_action: np.ndarray | None = None) -> None:
        buf = self.model.replay_buffer
        assert buf is not None
        info = {"TimeLimit.truncated": bool(truncated and not terminated)}
        buf.add(obs[None], next_obs[None], np.asarray(action)[None], np.array([reward]),
                np.array([terminated or truncated]), [info])
        self.obs.append(np.asarray(obs, dtype=np.float32))
        self.labels.append(np.asarray(action if expert_action is None else expert_action, dtype=np.float32))
        self.env_steps += 1


class AidedSAC(SAC):
    """SB3 SAC whose actor step adds the BC term (and normalises the Q term) like KLSAC's."""

    def set_aids(self, demo_obs: np.ndarray, demo_actions: np.ndarray, *, q_weight: float,
                 q_normalize: bool, bc_weight: float, seed: int) -> None:
        self._demo_obs = th.as_tensor(demo_obs, dtype=th.float32)
        self._demo_act = th.as_tensor(demo_actions, dtype=th.float32)
        self._q_weight, self._q_normalize, self._bc_weight = q_weight, q_normalize, bc_weight
        self._bc_gen = th.Generator().manual_seed(seed)

    def bc_loss(self, batch_size: int) -> th.Tensor:
        """``mean ||tanh(mean(s)) - a_E||^2`` on a batch of demonstration states."""
        idx = th.randint(0, self._demo_obs.shape[0], (batch_size,), generator=self._bc_gen)
        mean, _, _ = self.actor.get_action_dist_params(self._demo_obs[idx])
        return ((th.tanh(mean) - self._demo_act[idx]) ** 2).mean()

    def pretrain(self, steps: int, lr: float, batch_size: int) -> float:
        opt = th.optim.Adam(self.actor.parameters(), lr=lr)
        loss = th.tensor(float("nan"))
        for _ in range(steps):
            loss = self.bc_loss(batch_size)
            opt.zero_grad()
            loss.backward()
            opt.step()
        return float(loss.detach())

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:  # SAC.train + the aids
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        assert self.replay_buffer is not None
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = th.min(th.cat(self.critic_target(data.next_observations, next_actions), dim=1),
                                dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(-1, 1)
                target = data.rewards + (1 - data.dones) * self.gamma * next_q
            current = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()
            min_q = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1, keepdim=True)[0]
            scale = 1.0 / max(float(min_q.detach().abs().mean()), 1e-6) if self._q_normalize else 1.0
            actor_loss = self._q_weight * scale * (ent_coef * log_prob - min_q).mean()
            if self._bc_weight > 0:
                actor_loss = actor_loss + self._bc_weight * self.bc_loss(batch_size)
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps


def make_aided_sac(env: Any, seed: int) -> AidedSAC:
    """SB3-default SAC (``learning_starts`` 0: the buffer starts with the demonstrations)."""
    return AidedSAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, learning_starts=0)
