"""SB3 SAC, TD3 and DDPG with the training aids of the KLSAC learning configuration, for
side-by-side runs in ``benchmarks/learning_success.py --algo sac|td3|ddpg``.

The aids are the ones ``config/klsac.yaml`` gives KLSAC, applied the same way:

* the same demonstrations (``klsac_core.training.demonstrate``: the scripted expert with
  DART noise ``agent.demo_noise``, ``agent.demo_episodes`` episodes, the executed
  transitions into SAC's replay buffer, the clean expert actions into a BC store);
* behaviour-cloning pre-training of SAC's actor (``actor.bc_pretrain_steps`` Adam steps at
  ``actor.bc_pretrain_lr`` on ``mean ||tanh(mean(s)) - a_E||^2``, batch ``actor.batch_size``);
* the actor loss ``q_weight (alpha log pi - min Q) / mean|min Q| + bc_weight * BC`` of
  ``KLSAC._actor_step`` (``actor.q_normalize`` / ``q_weight`` / ``bc_weight``); for the
  deterministic actors of TD3 and DDPG the same without the entropy term,
  ``-q_weight Q1(s, mu(s)) / mean|Q1| + bc_weight ||mu(s) - a_E||^2`` (TD3+BC's form).

Everything else is SB3's algorithm with its defaults (as the paper ran its baselines):
networks, learning rates, gamma 0.99, tau 0.005, SAC's automatic entropy tuning, TD3's
policy delay 2 and target noise 0.2 (DDPG: SB3's DDPG = TD3 with one critic, no delay, no
target smoothing), one gradient step per env step; ``learning_starts`` is 0 because the
buffer starts with the demonstrations. One departure: SB3's TD3/DDPG explore with no
action noise unless given one; they get Gaussian noise of std 0.1 (in [-1, 1] action
units; the TD3 paper's and SB3's documented example setting), without which a
deterministic actor never leaves its clone.

Not an aid given to the baselines: KLSAC's ``actor.lookahead`` (its actor's Q term through
the UR5's forward kinematics, ``ur5_sim_bridge.envs.task.lookahead_model_contact``) and
``actor.q_action``; the SB3 critics are trained and used as SB3 does (a comparison row of
KLSAC's critic without the model: ``benchmarks/results/comparison_learning/before_lookahead/``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

__all__ = ["AidedDDPG", "AidedSAC", "AidedTD3", "DemoSink", "make_aided"]


class DemoSink:
    """What ``klsac_core.training.demonstrate`` writes into: the replay buffer of an SB3 off-policy model + a BC store."""

    def __init__(self, model: OffPolicyAlgorithm, seed: int) -> None:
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


class _Aids:
    """Demonstration store, BC loss and BC pre-training shared by the aided algorithms."""

    actor: Any
    _demo_obs: th.Tensor
    _demo_act: th.Tensor
    _bc_gen: th.Generator

    def set_aids(self, demo_obs: np.ndarray, demo_actions: np.ndarray, *, q_weight: float,
                 q_normalize: bool, bc_weight: float, seed: int) -> None:
        self._demo_obs = th.as_tensor(demo_obs, dtype=th.float32)
        self._demo_act = th.as_tensor(demo_actions, dtype=th.float32)
        self._q_weight, self._q_normalize, self._bc_weight = q_weight, q_normalize, bc_weight
        self._bc_gen = th.Generator().manual_seed(seed)

    def deterministic_action(self, obs: th.Tensor) -> th.Tensor:
        """The actor's deterministic action in ``[-1, 1]`` (what is evaluated)."""
        raise NotImplementedError

    def bc_loss(self, batch_size: int) -> th.Tensor:
        """``mean ||a_det(s) - a_E||^2`` on a batch of demonstration states."""
        idx = th.randint(0, self._demo_obs.shape[0], (batch_size,), generator=self._bc_gen)
        return ((self.deterministic_action(self._demo_obs[idx]) - self._demo_act[idx]) ** 2).mean()

    def pretrain(self, steps: int, lr: float, batch_size: int) -> float:
        opt = th.optim.Adam(self.actor.parameters(), lr=lr)
        loss = th.tensor(float("nan"))
        for _ in range(steps):
            loss = self.bc_loss(batch_size)
            opt.zero_grad()
            loss.backward()
            opt.step()
        self.after_pretrain()
        return float(loss.detach())

    def after_pretrain(self) -> None:
        """Hook after BC pre-training (TD3/DDPG: the target actor starts as the clone)."""

    def q_scale(self, q: th.Tensor) -> float:
        """``1 / mean|Q|`` with ``actor.q_normalize`` (TD3+BC's normalisation), else 1."""
        return 1.0 / max(float(q.detach().abs().mean()), 1e-6) if self._q_normalize else 1.0


class AidedSAC(_Aids, SAC):
    """SB3 SAC whose actor step adds the BC term (and normalises the Q term) like KLSAC's."""

    def deterministic_action(self, obs: th.Tensor) -> th.Tensor:
        mean, _, _ = self.actor.get_action_dist_params(obs)
        return th.tanh(mean)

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
            actor_loss = self._q_weight * self.q_scale(min_q) * (ent_coef * log_prob - min_q).mean()
            if self._bc_weight > 0:
                actor_loss = actor_loss + self._bc_weight * self.bc_loss(batch_size)
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps


class _AidedTD3Train(_Aids):
    """``TD3.train`` of SB3 2.9 with the aided actor loss (DDPG is SB3's TD3 subclass)."""

    def deterministic_action(self, obs: th.Tensor) -> th.Tensor:
        return self.actor(obs)  # type: ignore[no-any-return]

    def after_pretrain(self) -> None:
        m: Any = self
        m.actor_target.load_state_dict(m.actor.state_dict())

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        m: Any = self
        m.policy.set_training_mode(True)
        m._update_learning_rate([m.actor.optimizer, m.critic.optimizer])
        for _ in range(gradient_steps):
            m._n_updates += 1
            data = m.replay_buffer.sample(batch_size, env=m._vec_normalize_env)
            with th.no_grad():
                noise = data.actions.clone().data.normal_(0, m.target_policy_noise)
                noise = noise.clamp(-m.target_noise_clip, m.target_noise_clip)
                next_actions = (m.actor_target(data.next_observations) + noise).clamp(-1, 1)
                next_q = th.min(th.cat(m.critic_target(data.next_observations, next_actions), dim=1),
                                dim=1, keepdim=True)[0]
                target = data.rewards + (1 - data.dones) * m.gamma * next_q
            current = m.critic(data.observations, data.actions)
            critic_loss = sum(F.mse_loss(q, target) for q in current)
            m.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            m.critic.optimizer.step()
            if m._n_updates % m.policy_delay == 0:
                q1 = m.critic.q1_forward(data.observations, m.actor(data.observations))
                actor_loss = -self._q_weight * self.q_scale(q1) * q1.mean()
                if self._bc_weight > 0:
                    actor_loss = actor_loss + self._bc_weight * self.bc_loss(batch_size)
                m.actor.optimizer.zero_grad()
                actor_loss.backward()
                m.actor.optimizer.step()
                polyak_update(m.critic.parameters(), m.critic_target.parameters(), m.tau)
                polyak_update(m.actor.parameters(), m.actor_target.parameters(), m.tau)
                polyak_update(m.critic_batch_norm_stats, m.critic_batch_norm_stats_target, 1.0)
                polyak_update(m.actor_batch_norm_stats, m.actor_batch_norm_stats_target, 1.0)


class AidedTD3(_AidedTD3Train, TD3):
    """SB3 TD3 with the aids."""


class AidedDDPG(_AidedTD3Train, DDPG):
    """SB3 DDPG with the aids."""


#: Gaussian exploration noise of TD3 and DDPG [normalised action units] (module docstring).
EXPLORATION_STD = 0.1


def make_aided(algo: str, env: Any, seed: int) -> AidedSAC | AidedTD3 | AidedDDPG:
    """SB3-default ``algo`` (``learning_starts`` 0: the buffer starts with the demonstrations)."""
    if algo == "sac":
        return AidedSAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, learning_starts=0)
    cls = {"td3": AidedTD3, "ddpg": AidedDDPG}[algo]
    n = int(env.action_space.shape[0])
    noise = NormalActionNoise(np.zeros(n), np.full(n, EXPLORATION_STD))
    return cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, learning_starts=0,  # type: ignore[no-any-return]
               action_noise=noise)


def make_aided_sac(env: Any, seed: int) -> AidedSAC:
    """SB3-default SAC with the aids (:func:`make_aided`)."""
    model = make_aided("sac", env, seed)
    assert isinstance(model, AidedSAC)
    return model
