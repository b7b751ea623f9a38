cmake_minimum_required(VERSION 3.8)
project(klsac_interfaces)

find_package(ament_cmake REQUIRED)
find_package(klsac_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TaskStatus.msg"
  "msg/JointIncrement.msg"
  "msg/Transition.msg"
  "msg/PolicyWeights.msg"
  "msg/TrainerProgress.msg"
  "srv/ResetEpisode.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

# The PyPI ROS wheels' exported targets name include dirs that do not exist here
# (klsac_cmake; a no-op on a normal ROS install).
klsac_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
