# klsac_drop_missing_include_dirs()
#
# The PyPI ROS wheels were built in a manylinux image: their exported
# *__rosidl_generator_py targets name the build image's Python include dir
# (/opt/python/...), which does not exist here and fails CMake's generate step.
# Drop include dirs that do not exist from every target imported in the calling directory
# (a no-op on a normal ROS install, where all of them exist). Call it after
# rosidl_generate_interfaces(), which imports the generators' targets.
function(klsac_drop_missing_include_dirs)
  get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_tgt IN LISTS _imported)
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
endfunction()
