"""In-process reference of training over topics (no ROS): the same trainer loop and the
same acting code, with the topics replaced by function calls.

``train_reference`` runs, in one process and in this order, exactly what the lock-step
graph (``sim_node`` + ``policy_node`` in training mode + ``trainer_node`` with
``trainer.mode: lockstep``) does across processes:

1. the actor swaps in the newest weights (:class:`~.acting.PolicyHolder`) and samples
   ``a_t ~ pi(.|s_t)`` with its own seeded generator;
2. the environment steps with ``scale_action(a_t)`` (the mapping of
   ``klsac_core.training.train`` and of ``policy_node``; the sim bridge runs
   ``env.set_joint_targets`` with the same absolute target), the transition stores the
   actor's own ``a_t`` (as ``klsac_core.training.train`` does);
3. the transition goes to :meth:`~.loop.TrainerLoop.process`, which calls
   ``KLSAC.observe`` (Algorithm 2) and publishes new weights;
4. the first reset is seeded, later ones continue the env's stream (``reset_seed``).

The lock-step ROS run must therefore produce the same transitions, returns and policy
versions bit for bit (``tests/ros_training/test_lockstep_determinism.py``). The
asynchronous ROS run differs only in *when* weights reach the actor.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from klsac_core.agent import KLSAC
from klsac_core.config import KLSACConfig
from klsac_core.training import scale_action

from .acting import PolicyHolder, TransitionAssembler, reset_seed
from .config import TrainerConfig
from .conversions import TransitionRecord
from .ingest import EpisodeResult, IngestQueue
from .loop import LoopCallbacks, TrainerLoop
from .task_metrics import final_distances

__all__ = ["ReferenceRun", "train_reference"]


@dataclass
class ReferenceRun:
    """Result of :func:`train_reference`.

    Attributes:
        episodes: per-episode results (as the trainer node records them).
        transitions: every transition, in order.
        agent: the trained agent.
        loop: the trainer loop (statistics).
    """

    episodes: list[EpisodeResult] = field(default_factory=list)
    transitions: list[TransitionRecord] = field(default_factory=list)
    agent: KLSAC | None = None
    loop: TrainerLoop | None = None


def train_reference(
    env: gym.Env,
    klsac_cfg: KLSACConfig,
    trainer_cfg: TrainerConfig,
    episodes: int,
    first_seed: int = 0,
    actor_seed: int = 0,
    worker_id: str = "w0",
    keep_transitions: bool = True,
    callback: Callable[[EpisodeResult], object] | None = None,
    demonstrations: Any = None,
) -> ReferenceRun:
    """Train for ``episodes`` episodes in process, as the lock-step graph does.

    Args:
        env: the task (``klsac/UR5Grasp-v0``), unwrapped (its own step limit applies).
        klsac_cfg: Algorithm 2 hyper-parameters.
        trainer_cfg: the trainer schedule (run in lock-step order whatever ``mode`` says).
        episodes: episodes to run.
        first_seed: seed of the first reset.
        actor_seed: seed of the actor's sampler (``policy_node`` parameter ``seed``).
        worker_id: worker id in the records.
        keep_transitions: keep every record in the result.
        callback: called per episode; ``False`` stops.
        demonstrations: a bag ``TransitionDataset`` loaded into the fresh agent before the
            first episode (``trainer_node`` parameter ``demo_bags``), or None.
    """
    run = ReferenceRun()
    cfg = dataclasses.replace(trainer_cfg, mode="lockstep", weights_min_interval=0.0)
    agent = KLSAC(env.observation_space, env.action_space, klsac_cfg, seed=cfg.seed)
    if demonstrations is not None:
        from klsac_ros.bag.offline import add_dataset_demonstrations

        add_dataset_demonstrations(agent, demonstrations)
    holder = PolicyHolder(seed=actor_seed)
    loop = TrainerLoop(
        agent,
        cfg,
        IngestQueue(),
        LoopCallbacks(publish_weights=holder.offer, on_episode=run.episodes.append),
        episode_metrics=final_distances,
    )
    loop.publish_weights(force=True)
    asm = TransitionAssembler(worker_id)
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    for ep in range(episodes):
        seed = reset_seed(ep, first_seed)
        obs, _ = env.reset(seed=seed if seed >= 0 else None)
        step = 0
        done = False
        while not done:
            holder.swap()
            action = holder.predict(obs, deterministic=False)
            asm.decide(obs, action, holder.version, ep + 1, step, seed)
            next_obs, reward, terminated, truncated, info = env.step(scale_action(action, space))
            rec = asm.outcome(next_obs, float(reward), bool(terminated), bool(truncated), bool(info.get("success")))
            if keep_transitions:
                run.transitions.append(rec)
            n_before = len(run.episodes)
            loop.process([rec])
            obs = next_obs
            step += 1
            done = rec.done
            if callback is not None and len(run.episodes) > n_before and callback(run.episodes[-1]) is False:
                run.agent, run.loop = agent, loop
                return run
    run.agent, run.loop = agent, loop
    return run


def returns_of(run: ReferenceRun) -> np.ndarray:
    """Episode returns of a run, in order."""
    return np.array([e.episode_return for e in run.episodes])
