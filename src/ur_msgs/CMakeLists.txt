# The four ur_msgs interfaces this project uses (see README.md): wire-compatible with
# ros-industrial/ur_msgs 2.6.0 (same fields, constants and type hashes). The build adds
# klsac_cmake's include-directory clean-up for the PyPI ROS wheels (a no-op on a normal ROS
# install).
cmake_minimum_required(VERSION 3.14.4)
project(ur_msgs)

find_package(ament_cmake REQUIRED)
find_package(klsac_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

set(msg_files
  msg/Analog.msg
  msg/Digital.msg
  msg/IOStates.msg
)

set(srv_files
  srv/SetIO.srv
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  DEPENDENCIES builtin_interfaces
)

# The PyPI ROS wheels' exported targets name include dirs that do not exist here
# (klsac_cmake; a no-op on a normal ROS install).
klsac_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)

ament_package()
