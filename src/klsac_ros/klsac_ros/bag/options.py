"""Typed options of the bag tools, with defaults loaded from ``config/bag.yaml``.

Every field's default here equals the one in ``config/bag.yaml`` (a test checks it);
command-line flags override both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "DEFAULT_TOPICS",
    "DEFAULT_REGEX",
    "CAMERA_TOPICS",
    "RecordOptions",
    "PlayOptions",
    "load_config",
    "find_config",
    "TRAIN_KEYS",
]

#: Topics recorded by default: the KLSAC loop as the nodes name it (klsac_ros.params,
#: klsac_interfaces/msg/*.msg): state, UR commands, the policy's joint increments, object
#: (perception and simulator ground truth), target, obstacles, task status, transitions.
DEFAULT_TOPICS: tuple[str, ...] = (
    "/joint_states",
    "/forward_position_controller/commands",
    "/scaled_joint_trajectory_controller/joint_trajectory",
    "/klsac/policy/command",
    "/klsac/object_pose",
    "/klsac/sim/object_pose",
    "/klsac/task/target_pose",
    "/klsac/task/obstacles",
    "/klsac/task/status",
    "/klsac/transitions",
    "/tcp_pose_broadcaster/pose",
    "/speed_scaling_state_broadcaster/speed_scaling",
)

#: Also recorded by default: the same KLSAC topics under a worker namespace (/w0/klsac/...).
DEFAULT_REGEX = r"^/[^/]+/klsac/(transitions|policy/command|task/status)$"

#: Added by ``--cameras`` (RealSense D435i names, as realsense-ros publishes them).
CAMERA_TOPICS: tuple[str, ...] = (
    "/camera/camera/color/image_raw",
    "/camera/camera/color/camera_info",
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/camera/aligned_depth_to_color/camera_info",
)


@dataclass
class RecordOptions:
    """Options of ``record``.

    Attributes:
        output: bag folder to create (must not exist); ``None`` = ``rosbag2_<date>``.
        topics: exact topic names to record once they appear.
        regex: also record every topic whose name matches this regular expression.
        all_topics: record every topic (except ``/rosout``, ``/parameter_events``).
        exclude: regular expression of topics never to record.
        cameras: also record :data:`CAMERA_TOPICS`.
        camera_topics: the camera topics ``cameras`` adds.
        storage: ``mcap`` (default) or ``sqlite3``.
        compression: MCAP chunk compression: ``none``, ``zstd`` or ``lz4``.
        chunk_size: MCAP chunk size in bytes.
        flush_period: seconds between chunk flushes/commits: what a crash can lose at most.
        poll_period: seconds between graph polls for topics that appear later.
        qos_depth: history depth of the recording subscriptions.
        max_duration: stop after this many seconds (``None`` = until Ctrl-C/SIGTERM).
        max_messages: stop after this many messages (``None`` = no limit).
    """

    output: Path | None = None
    topics: list[str] = field(default_factory=lambda: list(DEFAULT_TOPICS))
    regex: str | None = DEFAULT_REGEX
    all_topics: bool = False
    exclude: str | None = None
    cameras: bool = False
    camera_topics: list[str] = field(default_factory=lambda: list(CAMERA_TOPICS))
    storage: str = "mcap"
    compression: str = "none"
    chunk_size: int = 786432
    flush_period: float = 1.0
    poll_period: float = 0.5
    qos_depth: int = 100
    max_duration: float | None = None
    max_messages: int | None = None


@dataclass
class PlayOptions:
    """Options of ``play``.

    Attributes:
        bag: bag to replay.
        rate: speed factor (2.0 = twice as fast).
        start_offset: seconds into the bag to start from.
        duration: play at most this many seconds of bag time (``None`` = all).
        loop: start over at the end, until stopped.
        topics: replay only these topics (``None`` = all).
        remap: ``{recorded topic: published topic}``.
        clock_rate: publish ``/clock`` (bag time) at this rate in Hz; 0 = no ``/clock``.
        delay: seconds to wait after creating the publishers, before the first message.
        wait_for_subscribers: wait up to this many seconds until every publisher has a
            subscriber (0 = do not wait).
        qos_depth: history depth of the replay publishers.
    """

    bag: Path = Path()
    rate: float = 1.0
    start_offset: float = 0.0
    duration: float | None = None
    loop: bool = False
    topics: list[str] | None = None
    remap: dict[str, str] = field(default_factory=dict)
    clock_rate: float = 0.0
    delay: float = 0.0
    wait_for_subscribers: float = 0.0
    qos_depth: int = 100


#: Keys of the ``train`` section: update count, seed, evaluation episodes, KLSAC config
#: overrides (``{section: {field: value}}``) and the actor regulariser of offline training
#: (``klsac_ros.bag.offline.train_offline``).
TRAIN_KEYS = ("steps", "seed", "eval_episodes", "klsac_overrides", "bc_weight", "q_weight",
              "critic_every")


def find_config(explicit: str | Path | None = None) -> Path | None:
    """``explicit``, else ``./config/bag.yaml``, else the installed share copy, else ``None``."""
    if explicit is not None:
        return Path(explicit)
    local = Path("config") / "bag.yaml"
    if local.is_file():
        return local
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("klsac_ros")) / "config" / "bag.yaml"
    except Exception:  # not installed through colcon
        return None
    return share if share.is_file() else None


def load_config(path: str | Path | None) -> dict[str, Any]:
    """The sections of a ``bag.yaml`` (``{}`` when ``path`` is ``None``).

    Raises:
        ValueError: the file is not a mapping, or a section has an unknown key.
    """
    if path is None:
        return {}
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of sections")
    known: dict[str, set[str]] = {
        "record": {f.name for f in dataclasses.fields(RecordOptions)},
        "play": {f.name for f in dataclasses.fields(PlayOptions)},
        "train": set(TRAIN_KEYS),
    }
    unknown_sections = set(data) - set(known)
    if unknown_sections:
        raise ValueError(f"{path}: unknown section(s) {sorted(unknown_sections)}")
    for section, names in known.items():
        unknown = set(data.get(section) or {}) - names
        if unknown:
            raise ValueError(f"{path}: unknown {section} option(s): {sorted(unknown)}")
    return data
