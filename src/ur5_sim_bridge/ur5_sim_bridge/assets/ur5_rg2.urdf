<?xml version="1.0"?>
<!-- UR5 (ros-industrial ur_description, meshes from example-robot-data, BSD-3) with an
     RG2-like parallel gripper. Joint limits and velocities as in the Universal Robots
     ROS 2 driver (elbow +-pi, others +-2pi, pi rad/s). Frames: base_link (ROS), base (UR
     controller / DH base = base_link rotated by pi about z), tool0 (flange, DH frame 6),
     tcp (gripper centre, 0.168 m along tool0 z; keep equal to kinematics.TCP_OFFSET).
     The two fingers are prismatic joints along tool0 y; joint value = half opening of the
     finger pads (0 = closed, 0.0425 = 85 mm open). The environment couples them with a
     JOINT_GEAR constraint so they move symmetrically. The wrist inertias of the old
     ur_description (0.11-0.22 kg m^2, about 100x too large) are replaced by solid-cylinder
     estimates. -->
<robot name="ur5_rg2">
  <material name="ur_grey"><color rgba="0.7 0.7 0.7 1"/></material>
  <material name="rg2_dark"><color rgba="0.2 0.2 0.22 1"/></material>
  <material name="rg2_light"><color rgba="0.85 0.85 0.85 1"/></material>
  <link name="base_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/base.stl"/></geometry></collision>
    <inertial><mass value="4.0"/><origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0" izz="0.0072"/></inertial>
  </link>
  <link name="shoulder_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/shoulder.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/shoulder.stl"/></geometry></collision>
    <inertial><mass value="3.7"/><origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="0.010267495893" ixy="0" ixz="0" iyy="0.010267495893" iyz="0" izz="0.00666"/></inertial>
  </link>
  <link name="upper_arm_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/upperarm.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/upperarm.stl"/></geometry></collision>
    <inertial><mass value="8.393"/><origin xyz="0 0 0.28" rpy="0 0 0"/>
      <inertia ixx="0.22689067591" ixy="0" ixz="0" iyy="0.22689067591" iyz="0" izz="0.0151074"/></inertial>
  </link>
  <link name="forearm_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/forearm.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/forearm.stl"/></geometry></collision>
    <inertial><mass value="2.275"/><origin xyz="0 0 0.25" rpy="0 0 0"/>
      <inertia ixx="0.049443313556" ixy="0" ixz="0" iyy="0.049443313556" iyz="0" izz="0.004095"/></inertial>
  </link>
  <link name="wrist_1_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/wrist1.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/wrist1.stl"/></geometry></collision>
    <inertial><mass value="1.219"/><origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00195" ixy="0" ixz="0" iyy="0.00195" iyz="0" izz="0.000975"/></inertial>
  </link>
  <link name="wrist_2_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/wrist2.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/wrist2.stl"/></geometry></collision>
    <inertial><mass value="1.219"/><origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00195" ixy="0" ixz="0" iyy="0.00195" iyz="0" izz="0.000975"/></inertial>
  </link>
  <link name="wrist_3_link">
    <visual><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/wrist3.dae"/></geometry></visual>
    <collision><geometry><mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/collision/wrist3.stl"/></geometry></collision>
    <inertial><mass value="0.1879"/><origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="8.5e-05" ixy="0" ixz="0" iyy="8.5e-05" iyz="0" izz="0.000132"/></inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.57079632679 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159265359" upper="3.14159265359" effort="150" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.57079632679 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.28318530718" upper="6.28318530718" effort="28" velocity="3.14159265359"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="base">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/><child link="base"/><origin xyz="0 0 0" rpy="0 0 3.14159265359"/>
  </joint>
  <link name="tool0">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/><origin xyz="0 0.0823 0" rpy="-1.57079632679 0 0"/>
  </joint>
  <link name="rg2_body">
    <visual><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0375" length="0.01"/></geometry><material name="rg2_dark"/></visual>
    <visual><origin xyz="0 0 0.06"/><geometry><box size="0.045 0.095 0.10"/></geometry><material name="rg2_light"/></visual>
    <collision><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0375" length="0.01"/></geometry></collision>
    <collision><origin xyz="0 0 0.06"/><geometry><box size="0.045 0.095 0.10"/></geometry></collision>
    <inertial><mass value="0.65"/><origin xyz="0 0 0.055"/><inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0006"/></inertial>
  </link>
  <joint name="rg2_mount_joint" type="fixed">
    <parent link="tool0"/><child link="rg2_body"/><origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="rg2_left_finger">
    <visual><origin xyz="0 0.006 0"/><geometry><box size="0.03 0.012 0.07"/></geometry><material name="rg2_dark"/></visual>
    <collision><origin xyz="0 0.006 0"/><geometry><box size="0.03 0.012 0.07"/></geometry></collision>
    <inertial><mass value="0.05"/><origin xyz="0 0.006 0"/><inertia ixx="2.1e-5" ixy="0" ixz="0" iyy="2.4e-5" iyz="0" izz="4.4e-6"/></inertial>
  </link>
  <joint name="rg2_left_finger_joint" type="prismatic">
    <parent link="rg2_body"/><child link="rg2_left_finger"/>
    <origin xyz="0 0 0.145" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.0425" effort="60" velocity="0.5"/>
  </joint>
  <link name="rg2_right_finger">
    <visual><origin xyz="0 -0.006 0"/><geometry><box size="0.03 0.012 0.07"/></geometry><material name="rg2_dark"/></visual>
    <collision><origin xyz="0 -0.006 0"/><geometry><box size="0.03 0.012 0.07"/></geometry></collision>
    <inertial><mass value="0.05"/><origin xyz="0 -0.006 0"/><inertia ixx="2.1e-5" ixy="0" ixz="0" iyy="2.4e-5" iyz="0" izz="4.4e-6"/></inertial>
  </link>
  <joint name="rg2_right_finger_joint" type="prismatic">
    <parent link="rg2_body"/><child link="rg2_right_finger"/>
    <origin xyz="0 0 0.145" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.0425" effort="60" velocity="0.5"/>
  </joint>
  <link name="tcp">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
  <joint name="tcp_fixed_joint" type="fixed">
    <parent link="tool0"/><child link="tcp"/><origin xyz="0 0 0.168" rpy="0 0 0"/>
  </joint>
</robot>
