# tf2_msgs/msg/TFMessage, the one tf2_msgs interface this project uses (see README.md):
# wire-compatible with ros2/geometry2's tf2_msgs 0.36.x, the ROS 2 Jazzy release (same
# fields, same type hash). The include-directory clean-up below is the one
# klsac_interfaces/CMakeLists.txt needs for the PyPI ROS wheels (a no-op on a normal ROS
# install).
cmake_minimum_required(VERSION 3.14.4)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TFMessage.msg
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The PyPI ROS wheels were built in a manylinux image: their exported
# *__rosidl_generator_py targets name the build image's Python include dir
# (/opt/python/...), which does not exist here and fails CMake's generate step.
# Drop include dirs that do not exist from every imported target (no-op on a normal
# ROS install, where all of them exist).
get_property(_tf2_msgs_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _tf2_msgs_imported)
  get_target_property(_dirs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_kept "")
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^\\$<" OR EXISTS "${_d}")
        list(APPEND _kept "${_d}")
      endif()
    endforeach()
    set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)

ament_package()
