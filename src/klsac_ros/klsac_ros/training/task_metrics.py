"""Episode metrics of the UR5 grasping tasks, read from the last transition's next state.

The state layout is the one of :func:`ur5_sim_bridge.envs.task.build_observation`
(``[theta (6), g (3), b (3), y (3)(, o1, o2)]``) and the distances are computed by the
task code itself (:func:`ur5_sim_bridge.envs.task.distances`): the trainer reports the
same ``dist_object_gripper`` / ``dist_object_target`` as the environment's ``info``.
"""

from __future__ import annotations

from ur5_sim_bridge.envs.task import distances

from .conversions import TransitionRecord

__all__ = ["GRIPPER", "OBJECT", "TARGET", "final_distances"]

#: Slices of the gripper centre g, the object b and the target y in the state vector.
GRIPPER = slice(6, 9)
OBJECT = slice(9, 12)
TARGET = slice(12, 15)


def final_distances(rec: TransitionRecord) -> dict[str, float]:
    """``{"dist_object_gripper": d(b, g), "dist_object_target": d(b, y)}`` after ``rec``."""
    s = rec.next_obs
    d_bg, d_by = distances(s[OBJECT], s[GRIPPER], s[TARGET])
    return {"dist_object_gripper": d_bg, "dist_object_target": d_by}
