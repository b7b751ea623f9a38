"""Training mode of ``policy_node``: the acting worker of training over topics.

``policy_node`` with ``training:=true`` (and ``mode:=lockstep`` against ``sim_node``) creates
one :class:`TrainingWorker`, which adds to the node:

* a subscription to ``/klsac/policy/weights`` (transient_local: the latest version arrives
  even if the trainer started first); new weights are deserialised on arrival and swapped
  in between two control steps (:class:`~.acting.PolicyHolder`), never inside one;
* a subscription to the simulator's full ``TaskStatus`` (reward, end flags, success of the
  step that led to each state: computed by the env's task code);
* a publisher of ``klsac_interfaces/Transition`` on the relative topic
  ``klsac/transitions`` (``/w0/klsac/transitions`` in namespace ``/w0``), reliable, deep;
* a client of the sim bridge's reset service: the first episode starts with
  ``reset(episode_seed)``, later ones with ``reset(-1)`` (the env's own stream continues,
  as in ``klsac_core.training.train``), for ``episodes`` episodes (0: until stopped);
* with ``training_lockstep:=true``, a subscription to ``/klsac/trainer/progress``: the next
  control step waits until the trainer has processed every transition sent (the run then
  equals :func:`~.reference.train_reference` bit for bit).

For each state the simulator publishes, the node calls :meth:`TrainingWorker.step`
before deciding (it closes the previous decision into a transition, starts episodes and
applies the lock-step gate) and :meth:`TrainingWorker.on_decision` after a command went
out. Actions are sampled
(``deterministic`` is forced off) from the weights in use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node

from klsac_interfaces.msg import PolicyWeights, TaskStatus, TrainerProgress, Transition
from klsac_interfaces.srv import ResetEpisode

from .acting import EpisodeSequencer, LockstepGate, PolicyHolder, TransitionAssembler, reset_seed
from .conversions import progress_from_msg, transition_msg, weights_from_msg
from .qos import (
    PROGRESS_QOS,
    PROGRESS_TOPIC,
    TRANSITIONS_TOPIC,
    WEIGHTS_QOS,
    WEIGHTS_TOPIC,
    transition_qos,
)

__all__ = ["TRAINING_PARAMETERS", "TrainingWorker", "wait_for_first_weights"]


def _param_specs() -> tuple[Any, ...]:
    from klsac_common.params import ParamSpec

    return (
        ParamSpec("training", False, "training mode: act with the trainer's weights, publish transitions, reset "
                  "episodes through the sim bridge (needs mode lockstep)"),
        ParamSpec("worker_id", "", "worker id in the transitions ('' = the node's namespace without '/')"),
        ParamSpec("training_lockstep", False, "wait for /klsac/trainer/progress before each control step"),
        ParamSpec("episode_seed", 0, "seed of the first training episode's reset (then -1: continue)", (-1, 2**31 - 1)),
        ParamSpec("episodes", 0, "training episodes to run (0: until stopped)", (0, 10**9)),
        ParamSpec("reset_service", "klsac/sim/reset", "klsac_interfaces/srv/ResetEpisode of the sim bridge"),
        ParamSpec("weights_wait", 120.0, "seconds to wait for the first weights at start-up", (0.1, 86400.0)),
    )


#: Extra parameters of ``policy_node`` in training mode (declared by the node).
TRAINING_PARAMETERS: tuple[Any, ...] = _param_specs()


def wait_for_first_weights(node: Node, timeout: float) -> PolicyHolder:
    """Block until the trainer's latest weights arrive (transient_local), return a holder
    with them in use.

    Raises:
        TimeoutError: none within ``timeout`` seconds.
    """
    from rclpy.wait_for_message import wait_for_message

    ok, msg = wait_for_message(PolicyWeights, node, WEIGHTS_TOPIC, qos_profile=WEIGHTS_QOS, time_to_wait=timeout)
    if not ok or msg is None:
        raise TimeoutError(f"no weights on {WEIGHTS_TOPIC} within {timeout:.0f} s (is trainer_node running?)")
    holder = PolicyHolder(seed=int(node.get_parameter("seed").value))
    holder.offer(weights_from_msg(msg))
    holder.swap()
    return holder


class TrainingWorker:
    """The training side of ``policy_node`` (see the module docstring).

    Args:
        node: the policy node (parameters of :data:`TRAINING_PARAMETERS` declared).
        holder: the acting policy (also the node's ``policy``).
        params: values of :data:`TRAINING_PARAMETERS`.
        status_topic: the simulator's ``TaskStatus`` topic.
    """

    def __init__(self, node: Node, holder: PolicyHolder, params: dict[str, Any], status_topic: str) -> None:
        self.node = node
        self.holder = holder
        self.log = node.get_logger()
        ns = node.get_namespace().strip("/")
        self.worker_id = str(params["worker_id"]) or (ns.split("/")[-1] if ns else "w0")
        self.lockstep = bool(params["training_lockstep"])
        self.first_seed = int(params["episode_seed"])
        self.max_episodes = int(params["episodes"])
        self.asm = TransitionAssembler(self.worker_id)
        self.gate = LockstepGate(self.worker_id)
        self._status: dict[int, Any] = {}
        self._closed_stamp = -1
        self._current: tuple[int, int] | None = None  # (episode, step) of the state acted on
        self.episodes = EpisodeSequencer(self.first_seed, self.max_episodes)
        self.episodes_done = 0
        self._finished_logged = False
        self._pub = node.create_publisher(Transition, TRANSITIONS_TOPIC, transition_qos())
        node.create_subscription(PolicyWeights, WEIGHTS_TOPIC, self._on_weights, WEIGHTS_QOS)
        node.create_subscription(TaskStatus, status_topic, self._on_status, 10)
        if self.lockstep:
            node.create_subscription(TrainerProgress, PROGRESS_TOPIC, self._on_progress, PROGRESS_QOS)
        self._reset = node.create_client(ResetEpisode, str(params["reset_service"]))
        self.log.info(
            f"training mode: worker {self.worker_id} -> {self._pub.topic_name}, policy v{holder.version}, "
            f"{'lock-step with the trainer' if self.lockstep else 'asynchronous weights'}, first reset seed "
            f"{self.first_seed}, {self.max_episodes or 'unlimited'} episodes"
        )

    # ------------------------------------------------------------------ callbacks
    def _on_weights(self, msg: PolicyWeights) -> None:
        try:
            self.holder.offer(weights_from_msg(msg))
        except ValueError as err:
            self.log.error(f"ignored weights v{msg.version}: {err}")
            return
        self._retry()

    def _on_progress(self, msg: TrainerProgress) -> None:
        self.gate.update(progress_from_msg(msg))
        self._retry()

    def _on_status(self, msg: TaskStatus) -> None:
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        self._status[stamp] = msg
        if len(self._status) > 64:
            for k in sorted(self._status)[:-32]:
                del self._status[k]
        self._retry()

    def _retry(self) -> None:
        retry = getattr(self.node, "_maybe_retry", None)
        if retry is not None:
            import time

            retry(time.perf_counter_ns())

    # ------------------------------------------------------------------ per state
    def step(self, obs: np.ndarray, stamp_ns: int) -> str:
        """A state with every input paired arrived; what should the node do?

        Closes the pending decision with this state (once per stamp), starts episodes
        through the reset service and applies the lock-step gate.

        Returns:
            ``"act"`` (decide now), ``"wait"`` (keep the state pending: its TaskStatus has
            not arrived yet, or, in lock-step, the trainer has not caught up; retried when
            they arrive) or ``"skip"`` (no command for this state: the
            episode ended, a reset is on its way, or the training budget is spent).
        """
        status = self._status.get(stamp_ns)
        if status is None:
            return "wait"  # this node's full TaskStatus copy is still on its way (retried on arrival)
        episode, step, ended = int(status.episode), int(status.step), bool(status.terminated or status.truncated)
        if stamp_ns != self._closed_stamp:
            self._closed_stamp = stamp_ns
            self._close(obs, status, episode, step, stamp_ns)
        verdict = self.episodes.on_state(episode, step, ended)
        if verdict.action == "reset":
            assert verdict.seed is not None
            self._request_reset(verdict.seed)
        if verdict.action != "act":
            if self.episodes.finished and not self._finished_logged:
                self._finished_logged = True
                self.log.info(f"training episodes done: {self.episodes_done}, {self.asm.next_seq} transitions")
            return "skip"
        self._current = (episode, step)
        return "act" if self.may_act() else "wait"

    def _close(self, obs: np.ndarray, status: Any, episode: int, step: int, stamp_ns: int) -> None:
        if not self.asm.pending or self._current is None:
            return
        if (episode, step) != (self._current[0], self._current[1] + 1):
            self.asm.discard()  # the state does not follow the decision (reset, lost step)
            return
        rec = self.asm.outcome(obs, float(status.reward), bool(status.terminated), bool(status.truncated),
                               bool(status.success), stamp_ns)
        self._pub.publish(transition_msg(Transition, rec, status.header.stamp))
        if rec.done:
            self.episodes_done += 1

    def may_act(self) -> bool:
        """Swap in the newest weights; in lock-step, True once the trainer caught up."""
        self.holder.swap()
        return not self.lockstep or self.gate.ready(self.asm.next_seq, self.holder)

    def on_decision(self, obs: np.ndarray, action: np.ndarray) -> None:
        """The command for the current state went out: remember (s_t, a_t)."""
        if self._current is None:
            return
        episode, step = self._current
        self.asm.decide(obs, action, self.holder.version, episode, step,
                        reset_seed(self.episodes_started - 1, self.first_seed))

    # ------------------------------------------------------------------ episodes
    @property
    def episodes_started(self) -> int:
        return self.episodes.started

    @property
    def finished(self) -> bool:
        return self.episodes.finished

    def _request_reset(self, seed: int) -> None:
        """Call the reset service (the sequencer has marked the reset in flight)."""
        if not self._reset.service_is_ready():
            self.log.warning(f"waiting for {self._reset.srv_name}", throttle_duration_sec=5.0)
            self.episodes.reset_done(False)  # asked again at the next state (the sim re-sends when idle)
            return
        req = ResetEpisode.Request()
        req.seed = int(seed)
        self._reset.call_async(req).add_done_callback(self._on_reset_done)

    def _on_reset_done(self, future: Any) -> None:
        try:
            res = future.result()
        except Exception as err:  # noqa: BLE001
            res = None
            self.log.error(f"reset failed: {err!r}")
        if res is not None and not res.success:
            self.log.error(f"reset refused: {res.message}")
        self.episodes.reset_done(res is not None and bool(res.success))

    def stats(self) -> dict[str, Any]:
        return {
            "worker_id": self.worker_id,
            "transitions": self.asm.next_seq,
            "episodes_started": self.episodes_started,
            "episodes_done": self.episodes_done,
            "policy_version": self.holder.version,
            "swaps": self.holder.swaps,
            "finished": self.finished,
        }
