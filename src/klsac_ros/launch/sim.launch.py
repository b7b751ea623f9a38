"""Simulation bring-up for a real ROS 2 Jazzy install (``ros2 launch klsac_ros sim.launch.py``).

Starts the nodes of a profile of this package's ``config/nodes.yaml`` (default ``sim``:
sim_node + object_localizer + policy_node, lock-step, perception in the loop) with the same
parameters as ``klsac_ros bringup`` (the pure-Python equivalent used where ``launch`` is not
installed). When any node exits, the whole launch shuts down.

Arguments:
    profile:=sim | sim_ground_truth | sim_realtime
    checkpoint:=DIR        klsac_core checkpoint for policy_node
    config:=PATH           nodes YAML (default: share/klsac_ros/config/nodes.yaml)
    obstacles:=true|false  obstacle task in sim_node
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription  # type: ignore[attr-defined]
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown  # type: ignore[attr-defined]
from launch.substitutions import LaunchConfiguration  # type: ignore[attr-defined]
from launch_ros.actions import Node  # type: ignore[attr-defined]

from klsac_ros.nodes_config import load_profile


def _nodes(context, *args, **kwargs):
    config = LaunchConfiguration("config").perform(context)
    profile = LaunchConfiguration("profile").perform(context)
    checkpoint = LaunchConfiguration("checkpoint").perform(context)
    obstacles = LaunchConfiguration("obstacles").perform(context).lower() == "true"
    overrides = []
    if checkpoint:
        overrides.append(("policy_node", "checkpoint", checkpoint))
    if obstacles:
        overrides.append(("sim_node", "obstacles", True))
    prof = load_profile(config, profile, overrides)
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name or None,
            parameters=[*(str(f) for f in spec.params_files), dict(spec.parameters)],
            remappings=list(spec.remappings.items()),
            output="screen",
            on_exit=Shutdown(reason=f"{spec.key} exited"),
        )
        for spec in prof.nodes
    ]


def generate_launch_description():
    default_config = str(Path(get_package_share_directory("klsac_ros")) / "config" / "nodes.yaml")
    return LaunchDescription(
        [
            DeclareLaunchArgument("profile", default_value="sim"),
            DeclareLaunchArgument("checkpoint", default_value=""),
            DeclareLaunchArgument("config", default_value=default_config),
            DeclareLaunchArgument("obstacles", default_value="false"),
            OpaqueFunction(function=_nodes),
        ]
    )
