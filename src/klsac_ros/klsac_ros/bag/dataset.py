"""Offline dataset: KLSAC transitions ``(s, a, r, s', terminated, truncated)`` from bags.

Two sources:

``transitions``
    ``klsac_interfaces/msg/Transition`` messages (what an acting node in training mode
    publishes on ``[/<worker>]/klsac/transitions``), taken as recorded; ``seq`` gaps are
    reported as lost messages.
``topics``
    rebuilt from the raw topics of a simulated (or real) run: every message of one control
    step carries the same header stamp (``ur5_sim_bridge.sim_node``), so a state is
    ``/joint_states`` (joints by name) + object pose + ``/klsac/task/target_pose``
    [+ ``/klsac/task/obstacles``] + ``/klsac/task/status`` of one stamp; the observation is
    built with ``ur5_sim_bridge.envs.task.build_observation`` (gripper centre from forward
    kinematics, clipped to ``observation_bounds``), the action is the
    ``/klsac/policy/command`` ``action`` of that stamp, or else recovered from the UR
    command that followed the state, ``clip((q_cmd - q) / max_joint_step, -1, 1)``; the
    reward is recomputed with ``task.reward`` (Eq. (26)/(27)) on the next state and checked
    against the one the simulator reported.

Dataset layout (``.npz``, :meth:`TransitionDataset.save`): ``observations`` float32 (N, D),
``actions`` float32 (N, 6), ``rewards`` float32 (N,), ``next_observations`` float32 (N, D),
``terminated`` bool (N,), ``truncated`` bool (N,), ``success`` bool (N,), ``episodes``
int64 (N,) (dataset-wide episode index), ``steps`` int32 (N,) (step within the episode),
and ``meta`` (a JSON string: sources, task, report).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import BagError, MissingTopicError, TaskMismatchError
from .reader import BagReader

__all__ = [
    "TRANSITION_TYPE",
    "STATUS_TYPE",
    "INCREMENT_TYPE",
    "ACTION_DIM",
    "TopicLayout",
    "DatasetReport",
    "TransitionDataset",
    "from_transition_messages",
    "from_raw_topics",
    "load_bag_dataset",
    "expected_obs_dim",
]

TRANSITION_TYPE = "klsac_interfaces/msg/Transition"
STATUS_TYPE = "klsac_interfaces/msg/TaskStatus"
INCREMENT_TYPE = "klsac_interfaces/msg/JointIncrement"
ACTION_DIM = 6
_OBS_DIMS = {15: "grasping (15-D)", 21: "grasping with obstacles (21-D)"}


def expected_obs_dim(obstacles: bool) -> int:
    """State size of the task (Section 4.2): 15, or 21 with obstacles."""
    from ur5_sim_bridge.envs.task import OBS_DIM, OBS_DIM_OBSTACLES

    return OBS_DIM_OBSTACLES if obstacles else OBS_DIM


def _task_name(dim: int) -> str:
    return _OBS_DIMS.get(dim, f"unknown task ({dim}-D)")


@dataclass(frozen=True)
class TopicLayout:
    """Topic names of a run (defaults: those of ``sim_node`` and ``policy_node``)."""

    joint_states: str = "/joint_states"
    object_ground_truth: str = "/klsac/sim/object_pose"
    object_perception: str = "/klsac/object_pose"
    target: str = "/klsac/task/target_pose"
    obstacles: str = "/klsac/task/obstacles"
    status: str = "/klsac/task/status"
    increment: str = "/klsac/policy/command"
    forward: str = "/forward_position_controller/commands"
    trajectory: str = "/scaled_joint_trajectory_controller/joint_trajectory"


@dataclass
class DatasetReport:
    """How a dataset was built and what was wrong on the way."""

    source: str = ""
    bags: list[str] = field(default_factory=list)
    transitions: int = 0
    episodes: int = 0
    lost_messages: int = 0
    dropped_steps: int = 0
    reward_checked: int = 0
    reward_max_abs_error: float = 0.0
    action_sources: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def merge(self, other: DatasetReport) -> None:
        self.source = ",".join(sorted(set(filter(None, [*self.source.split(","), other.source]))))
        self.bags += other.bags
        self.transitions += other.transitions
        self.episodes += other.episodes
        self.lost_messages += other.lost_messages
        self.dropped_steps += other.dropped_steps
        self.reward_checked += other.reward_checked
        self.reward_max_abs_error = max(self.reward_max_abs_error, other.reward_max_abs_error)
        for key, count in other.action_sources.items():
            self.action_sources[key] = self.action_sources.get(key, 0) + count
        self.problems += other.problems


@dataclass
class TransitionDataset:
    """Transitions as arrays (see the module docstring for the layout)."""

    observations: NDArray[np.float32]
    actions: NDArray[np.float32]
    rewards: NDArray[np.float32]
    next_observations: NDArray[np.float32]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    success: NDArray[np.bool_]
    episodes: NDArray[np.int64]
    steps: NDArray[np.int32]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def num_episodes(self) -> int:
        return int(np.unique(self.episodes).size)

    @classmethod
    def from_rows(cls, rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None) -> TransitionDataset:
        """Build from dicts with keys obs, action, reward, next_obs, terminated, truncated,
        success, episode, step (all rows must have the same observation size)."""
        if not rows:
            return cls.empty(0, meta)
        return cls(
            observations=np.asarray([r["obs"] for r in rows], dtype=np.float32),
            actions=np.asarray([r["action"] for r in rows], dtype=np.float32),
            rewards=np.asarray([r["reward"] for r in rows], dtype=np.float32),
            next_observations=np.asarray([r["next_obs"] for r in rows], dtype=np.float32),
            terminated=np.asarray([r["terminated"] for r in rows], dtype=bool),
            truncated=np.asarray([r["truncated"] for r in rows], dtype=bool),
            success=np.asarray([r["success"] for r in rows], dtype=bool),
            episodes=np.asarray([r["episode"] for r in rows], dtype=np.int64),
            steps=np.asarray([r["step"] for r in rows], dtype=np.int32),
            meta=dict(meta or {}),
        )

    @classmethod
    def empty(cls, obs_dim: int, meta: dict[str, Any] | None = None) -> TransitionDataset:
        return cls(
            np.zeros((0, obs_dim), np.float32), np.zeros((0, ACTION_DIM), np.float32),
            np.zeros(0, np.float32), np.zeros((0, obs_dim), np.float32), np.zeros(0, bool),
            np.zeros(0, bool), np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0, np.int32),
            dict(meta or {}),
        )

    @classmethod
    def concatenate(cls, parts: Sequence[TransitionDataset]) -> TransitionDataset:
        """Join datasets; episode indices are renumbered so they stay distinct.

        Raises:
            TaskMismatchError: the parts have different observation sizes.
        """
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty(0)
        dims = {p.obs_dim for p in parts}
        if len(dims) > 1:
            raise TaskMismatchError(
                "cannot mix tasks: observation sizes " + ", ".join(_task_name(d) for d in sorted(dims))
            )
        offset = 0
        episodes = []
        for part in parts:
            _, inverse = np.unique(part.episodes, return_inverse=True)
            episodes.append(inverse.astype(np.int64) + offset)
            offset += int(inverse.max()) + 1
        return cls(
            observations=np.concatenate([p.observations for p in parts]),
            actions=np.concatenate([p.actions for p in parts]),
            rewards=np.concatenate([p.rewards for p in parts]),
            next_observations=np.concatenate([p.next_observations for p in parts]),
            terminated=np.concatenate([p.terminated for p in parts]),
            truncated=np.concatenate([p.truncated for p in parts]),
            success=np.concatenate([p.success for p in parts]),
            episodes=np.concatenate(episodes),
            steps=np.concatenate([p.steps for p in parts]),
            meta={"parts": [p.meta for p in parts]},
        )

    def validate(self, obs_dim: int | None = None) -> None:
        """Check shapes and values.

        Raises:
            TaskMismatchError: observation size differs from ``obs_dim`` or actions are not 6-D.
            BagError: non-finite values or inconsistent lengths.
        """
        n = len(self)
        if obs_dim is not None and n and self.obs_dim != obs_dim:
            raise TaskMismatchError(
                f"dataset holds {_task_name(self.obs_dim)} observations, the task expects "
                f"{_task_name(obs_dim)}: recorded from a different task?"
            )
        if n and self.actions.shape[1] != ACTION_DIM:
            raise TaskMismatchError(f"actions are {self.actions.shape[1]}-D, expected {ACTION_DIM}")
        for name in ("actions", "rewards", "next_observations", "terminated", "truncated",
                     "success", "episodes", "steps"):
            if getattr(self, name).shape[0] != n:
                raise BagError(f"dataset field {name} has {getattr(self, name).shape[0]} rows, not {n}")
        for name in ("observations", "actions", "rewards", "next_observations"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise BagError(f"dataset field {name} contains NaN/inf")

    def episode_returns(self) -> NDArray[np.float64]:
        """Sum of rewards per episode (in episode-index order)."""
        ids, inverse = np.unique(self.episodes, return_inverse=True)
        sums = np.bincount(inverse, weights=self.rewards.astype(np.float64), minlength=ids.size)
        return np.asarray(sums, dtype=np.float64)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            Path(path),
            observations=self.observations, actions=self.actions, rewards=self.rewards,
            next_observations=self.next_observations, terminated=self.terminated,
            truncated=self.truncated, success=self.success, episodes=self.episodes,
            steps=self.steps, meta=np.array(json.dumps(self.meta, default=str)),
        )

    @classmethod
    def load(cls, path: str | Path) -> TransitionDataset:
        with np.load(Path(path), allow_pickle=False) as data:
            return cls(
                observations=data["observations"], actions=data["actions"],
                rewards=data["rewards"], next_observations=data["next_observations"],
                terminated=data["terminated"], truncated=data["truncated"],
                success=data["success"], episodes=data["episodes"], steps=data["steps"],
                meta=json.loads(str(data["meta"])),
            )


def _array(values: Any) -> NDArray[np.float64]:
    return np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.float64)


def _transition_topics(reader: BagReader) -> list[str]:
    return sorted(t.name for t in reader.topics.values() if t.msgtype == TRANSITION_TYPE)


def from_transition_messages(
    reader: BagReader, topics: Iterable[str] | None = None
) -> tuple[TransitionDataset, DatasetReport]:
    """Dataset of the recorded ``Transition`` messages.

    Raises:
        MissingTopicError: the bag has no Transition topic.
        TaskMismatchError: observations of different sizes in one bag.
    """
    names = list(topics) if topics is not None else _transition_topics(reader)
    if not names:
        raise MissingTopicError(f"bag {reader.path} has no {TRANSITION_TYPE} topic")
    reader.require(names)
    report = DatasetReport(source="transitions", bags=[str(reader.path)])
    rows: list[dict[str, Any]] = []
    last_seq: dict[tuple[str, str], int] = {}
    dims: set[int] = set()
    episode_ids: dict[tuple[str, str, int], int] = {}
    for stored in reader.messages(names):
        msg = reader.decode(stored)
        worker = str(getattr(msg, "worker_id", "") or stored.topic)
        seq = getattr(msg, "seq", None)
        if seq is not None:
            key = (stored.topic, worker)
            if key in last_seq and int(seq) > last_seq[key] + 1:
                report.lost_messages += int(seq) - last_seq[key] - 1
            last_seq[key] = int(seq)
        obs, nxt, act = _array(msg.observation), _array(msg.next_observation), _array(msg.action)
        if obs.shape != nxt.shape or act.shape != (ACTION_DIM,):
            report.dropped_steps += 1
            report.problems.append(
                f"{stored.topic}: malformed transition (obs {obs.shape}, next {nxt.shape}, "
                f"action {act.shape}) skipped"
            )
            continue
        dims.add(obs.size)
        rows.append({
            "obs": obs, "action": act, "reward": float(msg.reward), "next_obs": nxt,
            "terminated": bool(msg.terminated), "truncated": bool(msg.truncated),
            "success": bool(getattr(msg, "success", False)),
            "episode": episode_ids.setdefault((stored.topic, worker, int(msg.episode)), len(episode_ids)),
            "step": int(msg.step),
        })
    if len(dims) > 1:
        raise TaskMismatchError(
            f"bag {reader.path} mixes observation sizes {sorted(dims)} on {names}"
        )
    if report.lost_messages:
        report.problems.append(f"{report.lost_messages} transition(s) lost (seq gaps)")
    report.action_sources["transition"] = len(rows)
    data = TransitionDataset.from_rows(rows, {"bag": str(reader.path), "source": "transitions"})
    report.transitions = len(data)
    report.episodes = data.num_episodes if len(data) else 0
    return data, report


@dataclass
class _State:
    q: NDArray[np.float64] | None = None
    received_ns: int = 0
    obj: NDArray[np.float64] | None = None
    target: NDArray[np.float64] | None = None
    obstacles: NDArray[np.float64] | None = None
    status: Any = None
    action: NDArray[np.float64] | None = None


class _Segments:
    """Per-topic run counter: a header stamp going backwards starts a new run (restart)."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        self.run: dict[str, int] = {}

    def key(self, topic: str, stamp: int) -> tuple[int, int]:
        if stamp < self.last.get(topic, -1):
            self.run[topic] = self.run.get(topic, 0) + 1
        self.last[topic] = stamp
        return self.run.get(topic, 0), stamp


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _position(msg: Any) -> NDArray[np.float64]:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z], dtype=np.float64)


def from_raw_topics(
    reader: BagReader,
    env_config: Any,
    *,
    layout: TopicLayout = TopicLayout(),
    object_source: str = "ground_truth",
    obstacles: bool | None = None,
) -> tuple[TransitionDataset, DatasetReport]:
    """Rebuild transitions from the raw topics (see the module docstring).

    Args:
        reader: the bag.
        env_config: ``ur5_sim_bridge.envs.config.EnvConfig`` of the run (reward weights,
            ``max_joint_step``, bounds).
        layout: topic names.
        object_source: ``ground_truth`` (``/klsac/sim/object_pose``) or ``perception``.
        obstacles: the task (``None``: from the obstacle count in the bag).

    Raises:
        MissingTopicError: a topic needed for states is not in the bag.
        TaskMismatchError: the bag's task differs from ``obstacles``.
    """
    from ur5_sim_bridge.conversions import JointNameError, joint_positions_by_name
    from ur5_sim_bridge.envs import task
    from ur5_sim_bridge.envs.kinematics import JOINT_NAMES, gripper_centre

    obj_topic = layout.object_ground_truth if object_source == "ground_truth" else layout.object_perception
    needed = [layout.joint_states, obj_topic, layout.target, layout.status]
    reader.require(needed)
    report = DatasetReport(source="topics", bags=[str(reader.path)])
    wanted = set(needed) | {layout.obstacles, layout.increment, layout.forward, layout.trajectory}
    wanted &= set(reader.topics)
    states: dict[tuple[int, int], _State] = {}
    commands: list[tuple[int, str, NDArray[np.float64]]] = []  # (receive ns, kind, q target)
    segments = _Segments()
    for stored in reader.messages(wanted):
        msg = reader.decode(stored)
        topic = stored.topic
        if topic == layout.forward:
            positions = _array(msg.data)
            if positions.shape == (6,) and np.all(np.isfinite(positions)):
                commands.append((stored.log_ns, "forward", positions))
            continue
        if topic == layout.trajectory:
            if len(msg.points):
                try:
                    q_t = joint_positions_by_name(list(msg.joint_names), list(msg.points[-1].positions))
                    commands.append((stored.log_ns, "trajectory", q_t))
                except (JointNameError, ValueError) as err:
                    report.problems.append(f"{topic}: {err}")
            continue
        key = segments.key(topic, _stamp(msg))
        state = states.setdefault(key, _State())
        if topic == layout.joint_states:
            if state.q is None:  # the sim re-sends an idle state with the same stamp
                try:
                    state.q = joint_positions_by_name(list(msg.name), list(msg.position), JOINT_NAMES)
                    state.received_ns = stored.log_ns
                except (JointNameError, ValueError) as err:
                    report.problems.append(f"{topic}: {err}")
        elif topic == obj_topic:
            state.obj = state.obj if state.obj is not None else _position(msg)
        elif topic == layout.target:
            state.target = state.target if state.target is not None else _position(msg)
        elif topic == layout.obstacles:
            if state.obstacles is None:
                state.obstacles = np.array(
                    [[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64
                ).reshape(-1, 3)
        elif topic == layout.status:
            state.status = state.status if state.status is not None else msg
        elif topic == layout.increment:
            if state.action is None and len(msg.action) == ACTION_DIM:
                state.action = _array(msg.action)

    complete = [
        (key, s) for key, s in sorted(states.items())
        if s.q is not None and s.obj is not None and s.target is not None and s.status is not None
    ]
    counts = {int(s.obstacles.shape[0]) for _k, s in complete if s.obstacles is not None}
    bag_obstacles = bool(counts and max(counts) > 0)
    if obstacles is None:
        obstacles = bag_obstacles
    elif obstacles != bag_obstacles and counts:
        raise TaskMismatchError(
            f"bag {reader.path} is from the {'obstacle' if bag_obstacles else 'plain grasping'} "
            f"task ({_task_name(expected_obs_dim(bag_obstacles))}), expected "
            f"{_task_name(expected_obs_dim(obstacles))}"
        )
    low, high = task.observation_bounds(env_config, obstacles)
    step_size = float(env_config.max_joint_step)
    command_times = np.array([c[0] for c in commands], dtype=np.int64)

    def observation(s: _State) -> NDArray[np.float32]:
        assert s.q is not None and s.obj is not None and s.target is not None
        obs_points = s.obstacles if obstacles else None
        return task.build_observation(
            s.q, gripper_centre(s.q), s.obj, s.target, obs_points, low=low, high=high
        )

    rows: list[dict[str, Any]] = []
    max_err = 0.0
    for (key, s), (key2, s2) in zip(complete, complete[1:]):
        st, st2 = s.status, s2.status
        if key[0] != key2[0] or int(st2.episode) != int(st.episode) or int(st2.step) != int(st.step) + 1:
            continue
        if bool(st.terminated) or bool(st.truncated):
            continue
        assert s.q is not None and s2.q is not None and s2.obj is not None and s2.target is not None
        if s.action is not None:
            action, source = np.clip(s.action, -1.0, 1.0), "policy_command"
        else:
            lo = int(np.searchsorted(command_times, s.received_ns, side="left"))
            hi = int(np.searchsorted(command_times, s2.received_ns, side="left"))
            if hi <= lo:
                report.dropped_steps += 1
                continue
            _t, kind, q_cmd = commands[hi - 1]
            action, source = np.clip((q_cmd - s.q) / step_size, -1.0, 1.0), kind
        try:
            obs, nxt = observation(s), observation(s2)
            penalised = task.penalised_collision(bool(st2.collision), bool(obstacles), env_config)
            r = task.reward(s2.obj, gripper_centre(s2.q), s2.target, penalised, env_config)
        except ValueError as err:
            report.dropped_steps += 1
            report.problems.append(f"step at stamp {key[1]} ns: {err}")
            continue
        max_err = max(max_err, abs(r - float(st2.reward)))
        report.action_sources[source] = report.action_sources.get(source, 0) + 1
        rows.append({
            "obs": obs, "action": action, "reward": r, "next_obs": nxt,
            "terminated": bool(st2.terminated), "truncated": bool(st2.truncated),
            "success": bool(st2.success), "episode": key[0] * 10**9 + int(st.episode),
            "step": int(st.step),
        })
    report.reward_checked = len(rows)
    report.reward_max_abs_error = float(max_err)
    if report.dropped_steps:
        report.problems.append(f"{report.dropped_steps} step(s) without a command dropped")
    data = TransitionDataset.from_rows(rows, {"bag": str(reader.path), "source": "topics",
                                              "obstacles": obstacles})
    if len(data):
        data.episodes = np.unique(data.episodes, return_inverse=True)[1].astype(np.int64)
    report.transitions = len(data)
    report.episodes = data.num_episodes if len(data) else 0
    return data, report


def _check_measured_state(env_config: Any, bag: str | Path) -> None:
    """States rebuilt from topics are the measured-joint states of the default state
    contract; refuse an env config whose policy would read another (issue 17)."""
    from ur5_sim_bridge.envs.config import EnvConfig, state_contract

    have, default = state_contract(env_config), state_contract(EnvConfig())
    other = [f"{k}: {have[k]!r}" for k in have if have[k] != default[k]]
    if other:
        raise ValueError(f"bag {bag}: states rebuilt from /joint_states are the measured-joint states; the env "
                         f"config asks for another state ({', '.join(other)}); record the transitions topic instead")


def load_bag_dataset(
    bags: Sequence[str | Path],
    *,
    env_config: Any = None,
    source: str = "auto",
    obstacles: bool | None = None,
    object_source: str = "ground_truth",
) -> tuple[TransitionDataset, DatasetReport]:
    """Dataset from one or more bags (``source``: ``auto``, ``transitions`` or ``topics``).

    ``auto`` uses recorded transitions when a bag has them, else rebuilds from topics.

    Raises:
        BagError subclasses: unreadable bag, missing topics, task mismatch (named).
        ValueError: rebuilding from topics with an ``env_config`` whose state is not the
            measured joints' (``observe_setpoint``, ``observe_last_action``, ...; named).
    """
    if env_config is None:
        from ur5_sim_bridge.envs.config import EnvConfig

        env_config = EnvConfig()
    parts: list[TransitionDataset] = []
    report = DatasetReport()
    for bag in bags:
        with BagReader(bag) as reader:
            use = source
            if use == "auto":
                use = "transitions" if _transition_topics(reader) else "topics"
            if use == "transitions":
                data, part = from_transition_messages(reader)
            else:
                _check_measured_state(env_config, bag)
                data, part = from_raw_topics(
                    reader, env_config, obstacles=obstacles, object_source=object_source
                )
        if not len(data):
            part.problems.append(f"bag {bag}: no transition could be built")
        parts.append(data)
        report.merge(part)
    dataset = TransitionDataset.concatenate(parts)
    if obstacles is not None:
        dataset.validate(expected_obs_dim(obstacles))
    else:
        dataset.validate()
    dataset.meta = {"bags": [str(b) for b in bags], "report": report.to_dict()}
    report.transitions = len(dataset)
    report.episodes = dataset.num_episodes if len(dataset) else 0
    return dataset, report
