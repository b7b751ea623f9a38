"""Namespaced acting workers: the remappings that put one ``sim_node`` + ``policy_node``
pair under ``/<worker>`` (pure, no ROS).

The sim bridge and the policy node speak the UR driver's *absolute* topic names
(``/joint_states``, ``/scaled_joint_trajectory_controller/joint_trajectory``, ...), as a
drop-in replacement for the real cell must. A namespace (``__ns``) does not move absolute
names, so each worker remaps every one of them, ``/joint_states:=/w0/joint_states``, the
reset service and ``/clock`` included. Only the training topics stay global:
``/klsac/policy/weights``, ``/klsac/trainer/progress`` and ``/diagnostics``; the relative
``klsac/transitions`` lands in the worker's namespace by itself.
"""

from __future__ import annotations

__all__ = ["worker_names", "worker_remappings", "worker_ros_args"]


def worker_names() -> list[str]:
    """Every absolute topic/service name the sim bridge or the policy node uses."""
    from klsac_ros.params import POLICY_PARAMETERS
    from ur5_sim_bridge.sim_node import TOPICS

    names = set(TOPICS.values())
    names.update(str(p.default) for p in POLICY_PARAMETERS if p.name.endswith("_topic") and str(p.default).startswith("/"))
    names.add("/klsac/sim/reset")
    return sorted(names)


def worker_remappings(worker: str) -> dict[str, str]:
    """``name -> /<worker>name`` for :func:`worker_names` (``config/nodes.yaml`` layout)."""
    ns = "/" + worker.strip("/")
    return {name: ns + name for name in worker_names()}


def worker_ros_args(worker: str) -> list[str]:
    """``--ros-args`` items (without ``--ros-args``) for one node of worker ``worker``."""
    args = ["-r", f"__ns:=/{worker.strip('/')}"]
    for src, dst in worker_remappings(worker).items():
        args += ["-r", f"{src}:={dst}"]
    return args
