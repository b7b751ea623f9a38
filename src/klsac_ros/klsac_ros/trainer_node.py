"""``ros2 run klsac_ros trainer_node``: KLSAC (Algorithm 2) trained from transitions on topics.

==================================  ==================================  =========================
topic / service                     type                                QoS
==================================  ==================================  =========================
``/<w>/klsac/transitions`` (sub)    klsac_interfaces/Transition         reliable, keep-last 100000
``/klsac/policy/weights`` (pub)     klsac_interfaces/PolicyWeights      reliable, transient_local,
                                                                        depth 1
``/klsac/trainer/progress`` (pub)   klsac_interfaces/TrainerProgress    reliable, transient_local,
                                                                        depth 10
``/diagnostics`` (pub)              diagnostic_msgs/DiagnosticArray     reliable, depth 10
``~/checkpoint`` (service)          std_srvs/Trigger                    write a checkpoint now
==================================  ==================================  =========================

One subscription per worker ``<w>`` of the ``workers`` parameter (``w0`` ->
``/w0/klsac/transitions``). Each transition is validated in the subscription callback
(sizes, NaN/inf, action range, worker id, sequence number); malformed ones are counted
by reason and logged (throttled), never stored. Accepted ones go through a queue to the
trainer thread (:mod:`klsac_ros.training.loop`), which runs warm-up, the ALD dictionary
build, the LS²BR critic solves and the delayed actor updates on its own schedule, so
ingestion never waits behind a solve. The subscriptions are raw: the serialized bytes are
parsed straight into numpy (:func:`klsac_ros.training.conversions.record_from_cdr`,
~4x cheaper than rclpy's message conversion), and pending messages are taken in a tight
loop inside the callback (one executor wake-up per burst instead of per message).

Hyper-parameters come from ``config_file`` (``config/trainer.yaml``: ``klsac:`` is the
``klsac_core.config.KLSACConfig`` of in-process training, ``trainer:`` the schedule);
ROS parameters only name files, workers and resources. With ``checkpoint_dir`` set the
node writes atomic checkpoints every ``trainer.checkpoint_interval`` seconds and at
shutdown, and on start-up (``resume:=true``) resumes from the newest one -- replay buffer
included -- and reports what was lost: the transitions each worker published after that
checkpoint, counted exactly from the workers' sequence numbers when they reconnect.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from gymnasium import spaces
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger

from klsac_common.node_main import run_node
from klsac_common.params import ParamSpec, declare_parameters
from klsac_core.errors import CheckpointError
from klsac_interfaces.msg import PolicyWeights, TrainerProgress, Transition
from klsac_ros.training.config import TrainerConfig, load_training_config, trainer_config_from_dict
from klsac_ros.training.conversions import (
    ProgressInfo,
    WeightsInfo,
    diagnostics_msg,
    progress_msg,
    record_from_cdr,
    weights_msg,
)
from klsac_ros.training.ingest import (
    REJECT_REASONS,
    EpisodeResult,
    IngestQueue,
    SequenceTracker,
    TransitionValidator,
)
from klsac_ros.training.loop import LoopCallbacks, TrainerLoop, new_run_state
from klsac_ros.training.qos import (
    DIAGNOSTICS_TOPIC,
    PROGRESS_QOS,
    PROGRESS_TOPIC,
    TRANSITION_DEPTH,
    WEIGHTS_QOS,
    WEIGHTS_TOPIC,
    transition_qos,
    worker_topic,
)
from klsac_ros.training.resume import load_latest
from klsac_ros.training.task_metrics import final_distances
from klsac_ros.training.threads import limit_threads
from ur5_sim_bridge.envs.config import EnvConfig, load_env_config
from ur5_sim_bridge.envs.task import observation_bounds, reward_bounds
from ur5_sim_bridge.ratelimit import RateLimiter

__all__ = ["TRAINER_PARAMETERS", "TrainerNode", "main", "resolve_path", "take_pending"]

TRAINER_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("config_file", "", "YAML with sections klsac: (KLSACConfig) and trainer: ('' = built-in defaults)"),
    ParamSpec("overrides", "", "YAML mapping merged over config_file, e.g. '{trainer: {mode: lockstep}}'"),
    ParamSpec("checkpoint_dir", "", "directory of the run's checkpoints ('' = no checkpoints)"),
    ParamSpec("checkpoint_rate_limit", 0.5, "~/checkpoint requests admitted per second (burst 2); more are "
              "refused: anyone on the DDS domain can call it", (0.001, 1000.0)),
    ParamSpec("signing_key_file", "", "sign every checkpoint generation with the key in this file, for a "
              "policy_node with the same signing_key_file ('' = unsigned)"),
    ParamSpec("resume", True, "resume from the newest checkpoint in checkpoint_dir if there is one"),
    ParamSpec("workers", ["w0"], "worker ids; worker w publishes on /<w>/klsac/transitions"),
    ParamSpec("env_config", "", "ur5_sim_bridge EnvConfig YAML of the workers' env ('' = defaults)"),
    ParamSpec("obstacles", False, "obstacle task (21-D state) instead of plain grasping (15-D)"),
    ParamSpec("demo_bags", "", "rosbag2 bag(s) of demonstration episodes, ':'-separated, loaded before "
              "training when the config asks for demonstrations (agent.demo_episodes)"),
    ParamSpec("torch_threads", 1, "torch intra-op threads of the trainer", (1, 64)),
    ParamSpec("blas_threads", 1, "OpenBLAS threads of numpy (the LS2BR solves)", (1, 64)),
    ParamSpec("transition_depth", TRANSITION_DEPTH, "keep-last depth of the transition subscriptions", (1, 10_000_000)),
    ParamSpec("drain_limit", 10_000, "messages taken per callback in one burst", (1, 10_000_000)),
    ParamSpec("log_throttle", 5.0, "repeat a warning at most this often [s]", (0.0, 3600.0)),
)


def resolve_path(path: str) -> Path:
    """A config path as given, else relative to ``$KLSAC_REPO_ROOT`` (set by ``bin/klsac-run``)."""
    p = Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p
    root = os.environ.get("KLSAC_REPO_ROOT")
    if root and (Path(root) / p).exists():
        return Path(root) / p
    return p


def take_pending(sub: Subscription, limit: int) -> list[Any]:
    """Take up to ``limit`` messages already waiting on ``sub`` without the executor.

    The rclpy executor costs ~1 ms per callback here; taking the backlog in a loop (the
    call the executor itself makes, ``Subscription.handle.take_message``) is ~20x faster.
    """
    out: list[Any] = []
    handle = sub.handle
    for _ in range(limit):
        with handle:
            taken = handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            break
        out.append(taken[0])
    return out


class TrainerNode(Node):
    """The trainer (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("trainer_node", **kwargs)
        p = declare_parameters(self, TRAINER_PARAMETERS)
        self._p = p
        self._log = self.get_logger()
        self._throttle = float(p["log_throttle"])
        limit_threads(int(p["torch_threads"]), int(p["blas_threads"]))

        overrides = yaml.safe_load(p["overrides"]) if p["overrides"] else {}
        if not isinstance(overrides, dict):
            raise ValueError(f"parameter overrides must be a YAML mapping, got {p['overrides']!r}")
        if p["config_file"]:
            path = resolve_path(str(p["config_file"]))
            klsac_cfg, trainer_cfg = load_training_config(path, overrides)
            source = str(path)
        else:
            from klsac_core.config import config_from_dict

            klsac_cfg = config_from_dict(overrides.get("klsac") or {})
            trainer_cfg = trainer_config_from_dict(overrides.get("trainer"))
            source = "built-in defaults"
        env_cfg = load_env_config(resolve_path(str(p["env_config"]))) if p["env_config"] else EnvConfig()
        low, high = observation_bounds(env_cfg, bool(p["obstacles"]))
        obs_space = spaces.Box(low, high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)

        workers = [str(w).strip("/") for w in p["workers"]]
        if not workers or any(not w for w in workers) or len(set(workers)) != len(workers):
            raise ValueError(f"parameter workers must be distinct non-empty ids, got {p['workers']!r}")
        if trainer_cfg.mode == "lockstep" and len(workers) != 1:
            raise ValueError("trainer.mode lockstep needs exactly one worker")
        self.workers = workers
        self.trainer_cfg: TrainerConfig = trainer_cfg

        # -- agent: fresh or resumed -------------------------------------------------------
        from klsac_core.agent import KLSAC

        ckpt_dir = Path(str(p["checkpoint_dir"])).expanduser() if p["checkpoint_dir"] else None
        resumed = load_latest(ckpt_dir) if (ckpt_dir is not None and p["resume"]) else None
        if resumed is not None:
            agent = resumed.agent
            state = resumed.state
            state["restarts"] = int(state.get("restarts", 0)) + 1
            if agent.config != klsac_cfg:
                self._log.warning(
                    "the checkpoint's KLSAC config differs from the configured one: keeping the checkpoint's"
                )
            if agent.obs_dim != obs_space.shape[0]:
                raise ValueError(f"checkpoint has obs_dim {agent.obs_dim}, the task has {obs_space.shape[0]}")
            self._log.warning(resumed.summary())
        else:
            agent = KLSAC(obs_space, act_space, klsac_cfg, seed=trainer_cfg.seed)
            state = new_run_state()
            if ckpt_dir is None:
                self._log.warning("checkpoint_dir is empty: no checkpoints, a restart starts from scratch")
        if resumed is None:
            self._load_demonstrations(agent, str(p["demo_bags"]), env_cfg, bool(p["obstacles"]))
        self.resumed_from = str(resumed.path) if resumed is not None else ""
        self.resume_age = resumed.age if resumed is not None else math.nan

        # -- ingestion state ---------------------------------------------------------------
        self.queue = IngestQueue()
        r_low, r_high = reward_bounds(env_cfg)
        self.validator = TransitionValidator(agent.obs_dim, agent.act_dim, frozenset(workers),
                                             obs_low=low.astype(np.float64), obs_high=high.astype(np.float64),
                                             reward_low=r_low,
                                             reward_high=r_high)
        self.seq = SequenceTracker(state.get("worker_next_seq", {}), state.get("worker_session", {}))
        self._resume_pending = set(workers) if resumed is not None else set()
        self.received = 0
        self.accepted = 0
        self.rejected = {r: 0 for r in REJECT_REASONS}
        self.lost_since_resume = 0
        self.acting_version: dict[str, int] = {}
        self._first_accept_t = math.nan
        self._last_accept_t = math.nan
        self._ingest_cpu_s = 0.0
        self._drain_limit = int(p["drain_limit"])

        # -- publishers first (the loop publishes the initial weights on start) ----------------
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._weights_pub = self.create_publisher(PolicyWeights, WEIGHTS_TOPIC, WEIGHTS_QOS)
        self._progress_pub = self.create_publisher(TrainerProgress, PROGRESS_TOPIC, PROGRESS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, reliable)

        self.loop = TrainerLoop(
            agent,
            trainer_cfg,
            self.queue,
            LoopCallbacks(
                publish_weights=self._publish_weights,
                publish_progress=self._publish_progress,
                on_episode=self._on_episode,
                log=self._log_from_loop,
            ),
            run_state=state,
            checkpoint_dir=ckpt_dir,
            episode_metrics=final_distances,
        )
        self._checkpoint_limit = RateLimiter(float(p["checkpoint_rate_limit"]), burst=2)
        if p["signing_key_file"]:
            from klsac_core.checkpoint import load_signing_key

            self.loop.signing_key = load_signing_key(resolve_path(str(p["signing_key_file"])))

        group = MutuallyExclusiveCallbackGroup()
        qos = transition_qos(int(p["transition_depth"]))
        self._subs: dict[str, Subscription] = {}
        for w in workers:
            self._subs[w] = self.create_subscription(
                Transition, worker_topic(w), self._make_callback(w), qos, callback_group=group, raw=True
            )
        self.create_timer(trainer_cfg.diagnostics_period, self._publish_diagnostics, callback_group=group)
        self.create_service(Trigger, "~/checkpoint", self._on_checkpoint, callback_group=group)
        self.loop.start()
        self._log.info(
            f"trainer_node: run {self.loop.run_id}, {trainer_cfg.mode} schedule, config {source}, "
            f"workers {', '.join(worker_topic(w) for w in workers)}, obs {agent.obs_dim}-D, "
            f"warm-up {agent.config.agent.warmup_steps} transitions, checkpoints "
            f"{f'every {trainer_cfg.checkpoint_interval:g} s in {ckpt_dir}' if ckpt_dir else 'off'}"
        )

    def _load_demonstrations(self, agent: Any, spec: str, env_cfg: EnvConfig, obstacles: bool) -> None:
        """``demo_bags`` into the fresh agent (replay buffer + BC store), then its pre-training."""
        bags = [b for b in spec.split(":") if b]
        wanted = agent.config.agent.demo_episodes
        if not bags:
            if wanted:
                self._log.warning(f"agent.demo_episodes is {wanted} but the demo_bags parameter is empty: "
                                  "training without demonstrations")
            return
        from .bag.dataset import load_bag_dataset
        from .bag.offline import add_dataset_demonstrations

        dataset, _ = load_bag_dataset([resolve_path(b) for b in bags], env_config=env_cfg, obstacles=obstacles)
        out = add_dataset_demonstrations(agent, dataset)
        self._log.info(f"demonstrations: {int(out['episodes'])} episodes, {int(out['transitions'])} transitions "
                       f"from {', '.join(bags)}; {int(out['atoms_added'])} atoms, "
                       f"{int(out['bc_steps'])} BC pre-training steps (loss {out['bc_loss']:.4f})")
        if wanted and int(out["episodes"]) != wanted:
            self._log.warning(f"agent.demo_episodes is {wanted}, the bag(s) hold {int(out['episodes'])} episodes")

    # ------------------------------------------------------------------ ingestion
    def _make_callback(self, worker: str) -> Callable[[bytes], None]:
        def callback(msg: bytes) -> None:
            t0 = time.thread_time()
            self._ingest(worker, msg)
            for m in take_pending(self._subs[worker], self._drain_limit):
                self._ingest(worker, m)
            self._ingest_cpu_s += time.thread_time() - t0

        return callback

    def _reject(self, reason: str, worker: str, detail: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self._log.warning(
            f"rejected transition from {worker_topic(worker)} ({reason}): {detail}; "
            f"{sum(self.rejected.values())} rejected so far",
            throttle_duration_sec=self._throttle,
        )

    def _ingest(self, worker: str, data: bytes) -> None:
        self.received += 1
        try:
            rec = record_from_cdr(data)
        except Exception as err:  # noqa: BLE001 - CdrError, or anything else: never die on one message
            self._reject("malformed", worker, f"{len(data)} bytes: {err}")
            return
        reason = self.validator.check(rec, topic_worker=worker)
        if reason is not None:
            self._reject(reason, worker, f"worker_id={rec.worker_id!r} seq={rec.seq} "
                         f"sizes obs={rec.obs.size} action={rec.action.size} next_obs={rec.next_obs.size}")
            return
        verdict = self.seq.accept(rec.worker_id, rec.seq, rec.session)
        if not verdict.accepted:
            self._reject("duplicate", worker, f"seq {rec.seq} already received")
            return
        if verdict.restarted:
            self._log.info(f"worker {worker} restarted (new session {rec.session:x}) at seq {rec.seq}")
        if rec.worker_id in self._resume_pending:
            self._resume_pending.discard(rec.worker_id)
            self.lost_since_resume += verdict.lost
            first = rec.seq - verdict.lost
            self._log.warning(
                f"worker {worker} reconnected after the resume: {verdict.lost} transitions lost "
                + (f"(seq {first}..{rec.seq - 1}) " if verdict.lost else "")
                + f"since checkpoint {Path(self.resumed_from).name}"
            )
        elif verdict.lost:
            self._log.warning(
                f"worker {worker}: {verdict.lost} transitions missing before seq {rec.seq}",
                throttle_duration_sec=self._throttle,
            )
        self.accepted += 1
        self.acting_version[worker] = rec.policy_version
        self.queue.put(rec)
        now = time.monotonic()
        if self.accepted == 1:
            self._first_accept_t = now
        self._last_accept_t = now

    # ------------------------------------------------------------------ loop callbacks
    def _publish_weights(self, info: WeightsInfo) -> None:
        try:
            self._weights_pub.publish(weights_msg(PolicyWeights, info, self.get_clock().now().to_msg()))
        except Exception as err:  # noqa: BLE001 - context already shut down (final checkpoint)
            self._log.debug(f"weights not published: {err!r}")

    def _publish_progress(self, info: ProgressInfo) -> None:
        try:
            self._progress_pub.publish(progress_msg(TrainerProgress, info, self.get_clock().now().to_msg()))
        except Exception as err:  # noqa: BLE001
            self._log.debug(f"progress not published: {err!r}")

    def _on_episode(self, res: EpisodeResult) -> None:
        n = self.loop.episodes.episodes
        if n % 10 == 0 or n <= 3:
            s = self.loop.episodes.summary()
            self._log.info(
                f"episode {n} ({res.worker_id} #{res.episode}): return {res.episode_return:.1f}, "
                f"success {res.success}; last {self.loop.cfg.stats_window}: mean return "
                f"{s['return_mean']:.1f}, success rate {s['success_rate']:.2f}"
            )

    def _log_from_loop(self, level: str, text: str) -> None:
        # One call site per severity: rclpy caches the severity of a call site and raises
        # "Logger severity cannot be changed between calls" if one line logs two levels.
        if level == "error":
            self._log.error(text)
        elif level in ("warn", "warning"):
            self._log.warning(text)
        elif level == "debug":
            self._log.debug(text)
        else:
            self._log.info(text)

    # ------------------------------------------------------------------ diagnostics
    def stats(self) -> dict[str, Any]:
        """Everything ``/diagnostics`` reports (loop snapshot + ingestion counters)."""
        snap = self.loop.snapshot()
        lost = self.seq.lost()
        out: dict[str, Any] = {
            **snap,
            "received": self.received,
            "accepted": self.accepted,
            "rejected": sum(self.rejected.values()),
            **{f"rejected_{k}": v for k, v in self.rejected.items()},
            "lost": sum(lost.values()),
            "lost_since_resume": self.lost_since_resume,
            # first..last accepted transition: the ingestion rate of a burst (benchmark)
            "ingest_window_s": self._last_accept_t - self._first_accept_t,
            "ingest_rate": (self.accepted - 1) / (self._last_accept_t - self._first_accept_t)
            if self.accepted > 1 and self._last_accept_t > self._first_accept_t
            else math.nan,
            "ingest_us_per_msg": 1e6 * self._ingest_cpu_s / self.received if self.received else math.nan,
            "resumed_from": self.resumed_from,
            "trainer_thread_alive": self.loop.alive,
        }
        for w, n in self.seq.received().items():
            out[f"received_{w}"] = n
        for w, v in self.acting_version.items():
            out[f"acting_version_{w}"] = v  # policy version of the worker's latest transition
        return out

    def _publish_diagnostics(self) -> None:
        s = self.stats()
        if not s["trainer_thread_alive"]:
            level, text = 2, "trainer thread stopped"
        elif not s["critic_weights_finite"] or s["update_errors"]:
            level, text = 1, "non-finite critic weights or failed updates"
        else:
            level, text = 0, f"{s['phase']}: {s['transitions']} transitions, {s['episodes']} episodes"
        self._diag_pub.publish(
            diagnostics_msg(
                DiagnosticArray,
                DiagnosticStatus,
                KeyValue,
                f"{self.get_fully_qualified_name()}: training",
                "klsac_trainer",
                s,
                level,
                text,
                self.get_clock().now().to_msg(),
            )
        )

    def _on_checkpoint(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._checkpoint_limit.allow():
            response.success = False
            response.message = (f"rate limited ({self._checkpoint_limit.rate:g} checkpoint requests/s; "
                                f"{self._checkpoint_limit.refused} refused)")
            self._log.warning(response.message, throttle_duration_sec=self._throttle)
            return response
        if self.loop.checkpoint_dir is None:
            response.success = False
            response.message = "checkpoint_dir is not set"
            return response
        self.loop.request_checkpoint()
        response.success = True
        response.message = f"checkpoint requested ({self.loop.checkpoints} written so far)"
        return response

    def shutdown(self) -> None:
        """Stop the trainer thread and write the final checkpoint."""
        t0 = time.perf_counter()
        self.loop.stop()
        self._log.info(f"trainer stopped ({time.perf_counter() - t0:.2f} s): {self.loop.snapshot()['transitions']} transitions")


def main(args: list[str] | None = None) -> None:
    """Console entry point ``trainer_node`` (:func:`klsac_common.node_main.run_node`).

    SIGINT and SIGTERM stop the spin with the ROS context still valid, so the trainer
    thread finishes its update, writes the final checkpoint and logs before shutdown
    (:meth:`TrainerNode.shutdown`, the ``on_shutdown`` hook; SIGKILL skips all of that: the
    next start resumes from the last periodic checkpoint).
    """
    run_node("trainer_node", TrainerNode, args, start_errors=(CheckpointError, ValueError),
             on_shutdown=TrainerNode.shutdown)


if __name__ == "__main__":
    main()
