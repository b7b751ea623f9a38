# Run by find_package(klsac_cmake): define the helpers (installed in share/klsac_cmake/cmake,
# the folder of klsac_cmakeConfig.cmake).
include("${klsac_cmake_DIR}/klsac_drop_missing_include_dirs.cmake")
