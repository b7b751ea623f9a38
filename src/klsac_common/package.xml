<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>klsac_common</name>
  <version>0.1.0</version>
  <description>The helpers every KLSAC node shares, in one place: ParamSpec and the declare-parameters builder (descriptors with ranges and choices), the node entry (run_node), rigid-transform and quaternion conversions. numpy only at import (rcl_interfaces inside declare_parameters); depends on no other project package.</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
