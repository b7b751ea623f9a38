# tf2_msgs/msg/TFMessage, the one tf2_msgs interface this project uses (see README.md):
# wire-compatible with ros2/geometry2's tf2_msgs 0.36.x, the ROS 2 Jazzy release (same
# fields, same type hash). The build adds klsac_cmake's include-directory clean-up for the
# PyPI ROS wheels (a no-op on a normal ROS install).
cmake_minimum_required(VERSION 3.14.4)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(klsac_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TFMessage.msg
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The PyPI ROS wheels' exported targets name include dirs that do not exist here
# (klsac_cmake; a no-op on a normal ROS install).
klsac_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)

ament_package()
