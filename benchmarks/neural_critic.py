"""A diagnostic arm for the learning issue: KLSAC's own training loop with the LS2BR kernel
critic replaced by a twin neural critic trained by stochastic gradient on the same data.

Everything else is KLSAC's (``klsac_core.agent.KLSAC``): the same Table 1 actor on the same
normalised observations, the same demonstrations, pre-training, BC term and normalised
Eq. (20) actor loss, the same entropy temperature, discount, reward scale, replay buffer and
update schedule. Only the function class and the fitting of ``Q`` change, so a run of this
arm next to the shipped one isolates what the kernel critic contributes (docs/learning.md).
It is a benchmark, not a product: checkpoints of this arm are not written.

The critic: two MLPs ``Q_i(s, a)`` (``hidden``, ReLU) on ``concat(s_norm, a)``, each with a
Polyak target (``tau``), trained on uniform replay batches against the soft target of SAC,
``reward_scale r + gamma (1 - terminated) (min_i Qbar_i(s', a') - alpha log pi(a'|s'))`` with
``a' ~ pi(.|s')``, one Adam step per scheduled update (one per env step with
``agent.update_every: 1``). The actor ascends ``min(Q1, Q2)`` of the online networks.
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np
import torch
from torch import nn

from klsac_core.agent import KLSAC, UpdateStats


def _mlp(inp: int, hidden: tuple[int, ...], generator: torch.Generator) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = inp
    for h in (*hidden, 1):
        lin = nn.Linear(width, h)
        bound = 1.0 / np.sqrt(width)  # torch's default fan-in uniform, from an explicit generator
        with torch.no_grad():
            lin.weight.uniform_(-bound, bound, generator=generator)
            lin.bias.uniform_(-bound, bound, generator=generator)
        layers += [lin, nn.ReLU()]
        width = h
    return nn.Sequential(*layers[:-1])


class NeuralCriticKLSAC(KLSAC):
    """:class:`KLSAC` with a twin MLP critic in place of the Eq. (19) kernel solve."""

    def __init__(self, observation_space: Any, action_space: Any, config: Any = None, seed: int = 0,
                 hidden: tuple[int, ...] = (256, 256), lr: float = 3e-4, tau: float = 0.005,
                 batch_size: int = 256) -> None:
        super().__init__(observation_space, action_space, config, seed)
        gen = torch.Generator().manual_seed(int(np.random.SeedSequence(self.seed + 77).generate_state(1)[0]))
        inp = self.obs_dim + self.act_dim
        self.q_nets = nn.ModuleList([_mlp(inp, hidden, gen) for _ in range(2)])
        self.q_targets = copy.deepcopy(self.q_nets)
        for p in self.q_targets.parameters():
            p.requires_grad_(False)
        self.q_optimizer = torch.optim.Adam(self.q_nets.parameters(), lr=lr, foreach=True)
        self._q_params = list(self.q_nets.parameters())
        self._q_target_params = list(self.q_targets.parameters())
        self.q_tau = float(tau)
        self.q_batch = int(batch_size)
        self._q_loss = float("nan")
        self._q_mean = float("nan")

    def _q(self, nets: nn.ModuleList, obs_norm: torch.Tensor, action: torch.Tensor,
           ) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs_norm, action], dim=-1)
        return nets[0](x).squeeze(-1), nets[1](x).squeeze(-1)

    def _actor_q(self, obs_norm: torch.Tensor, action: torch.Tensor,
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        q1, q2 = self._q(self.q_nets, obs_norm, action)
        return q1, q2, torch.zeros(0)

    def _critic_step(self) -> None:
        cfg = self.config.critic
        idx = self.rng.integers(0, len(self.buffer), size=self.q_batch)
        b = self._transitions(idx)  # one-step, or critic.n_step rows
        obs = torch.as_tensor(self._norm_obs(b.obs), dtype=torch.float32)
        nxt = torch.as_tensor(self._norm_obs(b.next_obs), dtype=torch.float32)
        act = torch.as_tensor(b.action, dtype=torch.float32)
        reward = torch.as_tensor(cfg.reward_scale * b.reward, dtype=torch.float32)
        gamma = cfg.gamma if b.steps is None else cfg.gamma ** b.steps.astype(np.float64)
        discount = torch.as_tensor(gamma * (1.0 - b.terminated.astype(np.float64)), dtype=torch.float32)
        with torch.no_grad():
            a2, logp2 = self.actor.sample(nxt, self.torch_generator)
            t1, t2 = self._q(self.q_targets, nxt, a2)
            y = reward + discount * (torch.minimum(t1, t2) - self.alpha * logp2)
        q1, q2 = self._q(self.q_nets, obs, act)
        loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        self.q_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.q_optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._q_target_params, self._q_params, self.q_tau)  # Polyak
        self._q_loss = float(loss.detach())
        self._q_mean = float(q1.detach().mean())

    def update(self, atoms_added: int = 0, t0: float | None = None) -> UpdateStats:
        t0 = time.perf_counter() if t0 is None else t0
        self._critic_step()
        self.critic_updates += 1
        due, (actor_loss, alpha_loss, entropy, bc_loss, ratio) = self._actor_phase()
        return UpdateStats(
            env_steps=self.env_steps, critic_updates=self.critic_updates, critic_solved=True,
            critic_residual=self._q_loss, critic_method="mlp", q_mean=self._q_mean,
            dictionary_size=len(self.dictionary), atoms_added=atoms_added,
            actor_updated=due, actor_loss=actor_loss, alpha_loss=alpha_loss,
            alpha=self.alpha, entropy=entropy, seconds=time.perf_counter() - t0,
            bc_loss=bc_loss, q_entropy_ratio=ratio,
        )

    def save(self, directory: Any) -> Any:
        raise NotImplementedError("NeuralCriticKLSAC: a benchmark arm; its checkpoints are not written")
