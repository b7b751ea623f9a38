<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>klsac_cmake</name>
  <version>0.1.0</version>
  <description>CMake helpers shared by the KLSAC message packages (klsac_interfaces, ur_msgs, tf2_msgs): klsac_drop_missing_include_dirs(), which makes the PyPI ROS wheels' exported targets usable (a no-op on a normal ROS install).</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
