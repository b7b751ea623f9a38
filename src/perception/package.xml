<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>perception</name>
  <version>0.1.0</version>
  <description>ArUco + aligned-depth object localisation for a RealSense D435i (library + ROS 2 node).</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>klsac_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- any OpenCV with the aruco module: Ubuntu 24.04's 4.6 (legacy API) or the 4.7+/5.x wheels -->
  <exec_depend>python3-opencv</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
