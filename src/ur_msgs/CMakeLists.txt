# The four ur_msgs interfaces this project uses (see README.md): wire-compatible with
# ros-industrial/ur_msgs 2.6.0 (same fields, constants and type hashes). The include-
# directory clean-up below is the one klsac_interfaces/CMakeLists.txt needs for the PyPI
# ROS wheels (a no-op on a normal ROS install).
cmake_minimum_required(VERSION 3.14.4)
project(ur_msgs)

find_package(ament_cmake REQUIRED)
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

# The PyPI ROS wheels were built in a manylinux image: their exported
# *__rosidl_generator_py targets name the build image's Python include dir
# (/opt/python/...), which does not exist here and fails CMake's generate step.
# Drop include dirs that do not exist from every imported target (no-op on a normal
# ROS install, where all of them exist).
get_property(_ur_msgs_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _ur_msgs_imported)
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
