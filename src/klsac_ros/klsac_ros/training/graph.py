"""Namespaced acting workers: the ``--ros-args`` that put one ``sim_node`` + ``policy_node``
pair under ``/<worker>`` (pure, no ROS).

The sim bridge and the policy node use *relative* topic and service names
(``joint_states``, ``scaled_joint_trajectory_controller/joint_trajectory``,
``klsac/sim/reset``, ...): at the root namespace they resolve to the UR driver's and
realsense-ros' names (``/joint_states``, ...), which is the drop-in on a real cell; under
``__ns:=/w0`` every one of them moves to ``/w0/...`` by itself. Two names stay absolute by
design: the training topics every worker shares (``/klsac/policy/weights``,
``/klsac/trainer/progress``, ``/diagnostics``), and ``/clock``, which rclpy's time source
(``use_sim_time``) subscribes to by its absolute name, so a worker remaps it to its own
simulator's clock.
"""

from __future__ import annotations

__all__ = ["worker_remappings", "worker_ros_args"]


def worker_remappings(worker: str) -> dict[str, str]:
    """The one remapping a worker needs besides its namespace (klsac_ros's ``config/nodes.yaml``)."""
    return {"/clock": f"/{worker.strip('/')}/clock"}


def worker_ros_args(worker: str) -> list[str]:
    """``--ros-args`` items (without ``--ros-args``) for one node of worker ``worker``."""
    args = ["-r", f"__ns:=/{worker.strip('/')}"]
    for src, dst in worker_remappings(worker).items():
        args += ["-r", f"{src}:={dst}"]
    return args
