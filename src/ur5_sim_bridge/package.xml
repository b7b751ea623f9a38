<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ur5_sim_bridge</name>
  <version>0.1.0</version>
  <description>Simulated UR5 + RG2 + D435i in pybullet: gymnasium tasks and a ROS 2 bridge speaking the UR driver's topics.</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>klsac_common</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>klsac_interfaces</exec_depend>
  <exec_depend>ur_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
