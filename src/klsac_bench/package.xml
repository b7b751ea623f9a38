<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>klsac_bench</name>
  <version>0.1.0</version>
  <description>Comparison harness of the KLSAC paper (Tables 3-4, Figs. 2-5): KLSAC vs SB3 SAC/TD3/DDPG on the simulated UR5 tasks, resumable runs, reports with provenance. Sits above klsac_core, ur5_sim_bridge and perception; nothing below imports it.</description>
  <maintainer email="dev@klsac.invalid">KLSAC developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>klsac_common</exec_depend>
  <exec_depend>klsac_core</exec_depend>
  <exec_depend>ur5_sim_bridge</exec_depend>
  <exec_depend>perception</exec_depend>
  <!-- pip: stable-baselines3, gymnasium, matplotlib (requirements.txt) -->
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
