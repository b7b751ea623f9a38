"""RViz 2 on the KLSAC cell for a real ROS 2 Jazzy install (``ros2 launch klsac_ros rviz.launch.py``).

Opens ``share/klsac_ros/config/klsac.rviz`` (the repository's ``src/klsac_ros/config/klsac.rviz``): the
UR5 from ``/robot_description`` and ``/tf``, the tf frames (links, camera, cube, target),
the colour image, the perceived cube (marker and pose) and the task target. Start it next
to ``sim.launch.py`` or ``real.launch.py`` (same ``ROS_DOMAIN_ID``); on the PyPI-wheel
machines there is no rviz2.

Arguments:
    rviz_config:=PATH   RViz config (default: share/klsac_ros/config/klsac.rviz)
    use_sim_time:=true|false   true with the simulator's /clock (sim profiles)
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription  # type: ignore[attr-defined]
from launch.actions import DeclareLaunchArgument  # type: ignore[attr-defined]
from launch.substitutions import LaunchConfiguration  # type: ignore[attr-defined]
from launch_ros.actions import Node  # type: ignore[attr-defined]


def generate_launch_description():
    default_config = str(Path(get_package_share_directory("klsac_ros")) / "config" / "klsac.rviz")
    return LaunchDescription(
        [
            DeclareLaunchArgument("rviz_config", default_value=default_config, description="RViz config file"),
            DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                                  description="use the simulator's /clock"),
            Node(
                package="rviz2",
                executable="rviz2",
                arguments=["-d", LaunchConfiguration("rviz_config")],
                parameters=[{"use_sim_time": LaunchConfiguration("use_sim_time")}],
                output="screen",
            ),
        ]
    )
