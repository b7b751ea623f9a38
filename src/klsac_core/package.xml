<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>klsac_core</name>
  <version>0.1.0</version>
  <description>KLSAC learning core: ALD kernel features, LS2BR critic, SAC actor (pure numpy/torch, no ROS).</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
