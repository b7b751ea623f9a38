# CMake helpers of the KLSAC message packages, one home for what each of them needs: a
# package that uses them declares <buildtool_depend>klsac_cmake</buildtool_depend> and calls
# find_package(klsac_cmake REQUIRED); ament_package's CONFIG_EXTRAS then defines the
# functions of cmake/ (the ament_cmake_* way).
cmake_minimum_required(VERSION 3.8)
project(klsac_cmake NONE)

find_package(ament_cmake REQUIRED)

install(DIRECTORY cmake DESTINATION share/${PROJECT_NAME})

ament_package(CONFIG_EXTRAS "klsac_cmake-extras.cmake")
