<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ur_msgs</name>
  <version>2.6.0</version>
  <description>The ur_msgs interfaces this project uses (SetIO, IOStates, Digital, Analog), wire-compatible with ros-industrial/ur_msgs 2.6.0 (BSD-3-Clause): same fields, constants and type hashes. Skip it on a ROS install that has ros-jazzy-ur-msgs (README.md).</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>klsac_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>builtin_interfaces</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
