"""Real-cell bring-up (``ros2 launch klsac_ros real.launch.py robot_ip:=... checkpoint:=...``).

Starts the Universal Robots ROS 2 driver (``ur_robot_driver/ur_control.launch.py``, UR5,
scaled joint trajectory controller active), the RealSense D435i driver
(``realsense2_camera/rs_launch.py`` with depth aligned to colour) and the ``real`` profile
of this package's ``config/nodes.yaml`` (object_localizer + policy_node in real time). The
topic names are the drivers' own (``/joint_states``,
``/scaled_joint_trajectory_controller/joint_trajectory``,
``/camera/camera/color/image_raw``, ``/camera/camera/aligned_depth_to_color/image_raw``,
...), the same that ``ur5_sim_bridge sim_node`` publishes, so the policy and perception
nodes run unchanged on the simulator and on the cell.

Arguments:
    robot_ip:=IP               UR controller address (required)
    checkpoint:=DIR            klsac_core checkpoint for policy_node (required)
    command_interface:=trajectory | forward_position
    dry_run:=true|false        policy and gripper nodes decide and log but send nothing (default true)
    managed:=true|false        policy_node as a ROS 2 managed (lifecycle) node (default false)
    config:=PATH               nodes YAML (default: share/klsac_ros/config/nodes.yaml)
    launch_drivers:=true|false start the UR and RealSense drivers here (default true)
    profile:=real | real_camera_gripper   the nodes.yaml profile (real_camera_gripper: a model
                               whose state has the gripper the camera sees, with a second
                               object_localizer on the gripper's marker; docs/real_cell.md)

``managed:=true`` starts policy_node unconfigured: nothing is loaded or sent until
``ros2 lifecycle set /policy_node configure`` (loads the checkpoint) and ``activate`` (arms);
``deactivate`` disarms and ``~/arm`` is refused. Arming is then the activate transition, so
start it with ``dry_run:=false`` to move the arm (with ``dry_run:=true`` an active node
computes and sends nothing, and the gripper node stays in dry run too). The default stays
``false``: the unmanaged node with ``dry_run:=true`` and ``~/arm`` is today's procedure, and
a managed default under the ``dry_run:=true`` default would give a node that no transition
can arm. ``bringup --profile real -o policy_node.managed:=true`` is the same override.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription  # type: ignore[attr-defined]
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction, Shutdown  # type: ignore[attr-defined]
from launch.conditions import IfCondition  # type: ignore[attr-defined]
from launch.launch_description_sources import PythonLaunchDescriptionSource  # type: ignore[attr-defined]
from launch.substitutions import LaunchConfiguration  # type: ignore[attr-defined]
from launch_ros.actions import Node  # type: ignore[attr-defined]

from klsac_ros.nodes_config import load_profile
from klsac_ros.params import initial_joint_controller


def _nodes(context, *args, **kwargs):
    config = LaunchConfiguration("config").perform(context)
    dry_run = LaunchConfiguration("dry_run").perform(context).lower() == "true"
    managed = LaunchConfiguration("managed").perform(context).lower() == "true"
    overrides = [
        ("policy_node", "checkpoint", LaunchConfiguration("checkpoint").perform(context)),
        ("policy_node", "command_interface", LaunchConfiguration("command_interface").perform(context)),
        # every node that can move something: the arm (policy) and the gripper (set_io)
        ("policy_node", "dry_run", dry_run),
        ("gripper_node", "dry_run", dry_run),
        # a plain Node action: `ros2 lifecycle set` drives it (no transition is emitted here)
        ("policy_node", "managed", managed),
    ]
    prof = load_profile(config, LaunchConfiguration("profile").perform(context), overrides)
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


def _ur_driver(context, *args, **kwargs):
    # the driver starts the controller the policy commands (one home: klsac_ros.params)
    interface = LaunchConfiguration("command_interface").perform(context)
    return [IncludeLaunchDescription(
        PythonLaunchDescriptionSource(
            str(Path(get_package_share_directory("ur_robot_driver")) / "launch" / "ur_control.launch.py")
        ),
        launch_arguments={
            "ur_type": "ur5",
            "robot_ip": LaunchConfiguration("robot_ip"),
            "initial_joint_controller": initial_joint_controller(interface),
            "launch_rviz": "false",
        }.items(),
        condition=IfCondition(LaunchConfiguration("launch_drivers")),
    )]


def generate_launch_description():
    default_config = str(Path(get_package_share_directory("klsac_ros")) / "config" / "nodes.yaml")
    drivers = LaunchConfiguration("launch_drivers")
    ur = OpaqueFunction(function=_ur_driver)
    camera = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(
            str(Path(get_package_share_directory("realsense2_camera")) / "launch" / "rs_launch.py")
        ),
        launch_arguments={
            "camera_namespace": "camera",
            "camera_name": "camera",
            "align_depth.enable": "true",
            "enable_color": "true",
            "enable_depth": "true",
            "pointcloud.enable": "false",
            # object_localizer owns base_link -> camera_color_optical_frame (its calibration):
            # a tf frame has one parent, so the camera's own camera_link -> ... tree stays off
            "publish_tf": "false",
        }.items(),
        condition=IfCondition(drivers),
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument("robot_ip"),
            DeclareLaunchArgument("checkpoint"),
            DeclareLaunchArgument("command_interface", default_value="trajectory"),
            DeclareLaunchArgument("dry_run", default_value="true"),
            DeclareLaunchArgument(
                "managed",
                default_value="false",
                choices=["true", "false"],
                description="policy_node as a managed (lifecycle) node: starts unconfigured, "
                "`ros2 lifecycle set /policy_node configure` loads, `activate` arms (with dry_run:=false)",
            ),
            DeclareLaunchArgument("config", default_value=default_config),
            DeclareLaunchArgument("launch_drivers", default_value="true"),
            DeclareLaunchArgument("profile", default_value="real", choices=["real", "real_camera_gripper"],
                                  description="nodes.yaml profile: real_camera_gripper for a model trained on "
                                  "the gripper the camera sees (observe_camera_gripper)"),
            ur,
            camera,
            OpaqueFunction(function=_nodes),
        ]
    )
