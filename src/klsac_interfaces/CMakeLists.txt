cmake_minimum_required(VERSION 3.8)
project(klsac_interfaces)

find_package(ament_cmake REQUIRED)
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

# The PyPI ROS wheels were built in a manylinux image: their exported
# *__rosidl_generator_py targets name the build image's Python include dir
# (/opt/python/...), which does not exist here and fails CMake's generate step.
# Drop include dirs that do not exist from every imported target (no-op on a normal
# ROS install, where all of them exist).
get_property(_klsac_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _klsac_imported)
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
