<?xml version="1.0"?>
<!--
  The 3-DOF elbow arm of H. Wang, "Passivity-Based Adaptive Control for Visually Servoed
  Robotic Systems" (simulation section). Where each number comes from: README.md next to this
  file. Lengths: l1 = l2 = 2.1 m, l3 = 1.9 m (paper). Inertias are the non-physical values
  that reproduce the paper's 8 dynamic parameters (links 2 and 3: in-plane inertia only).
  Gravity must be 9.8 m/s^2 (set by visadapt.robot.load_robot; URDF cannot store it).
-->
<robot name="paper_3dof">

  <material name="grey"><color rgba="0.55 0.55 0.58 1.0"/></material>
  <material name="blue"><color rgba="0.20 0.40 0.80 1.0"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.15 1.0"/></material>
  <material name="red"><color rgba="0.85 0.15 0.15 1.0"/></material>

  <!-- fixed base: a flat plate on the ground (visual only, no dynamics) -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.8 0.8 0.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <!-- joint 1: vertical base axis Z0 -->
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" velocity="10" effort="2000"/>
  </joint>

  <!-- link 1: column of height l1 = 2.1 m; only its inertia about Z0 matters (a4 = 0.2578) -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.2578"/>
    </inertial>
    <visual>
      <origin xyz="0 0 1.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="2.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <!-- joint 2: shoulder, horizontal axis at height l1; Rx(pi/2) puts its z horizontal -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 2.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" velocity="10" effort="2000"/>
  </joint>

  <!-- link 2: l2 = 2.1 m along x; m2 = 1.5 kg at l2/2; in-plane inertia m2 l2^2/12 = 0.55125 -->
  <link name="link2">
    <inertial>
      <origin xyz="1.05 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.55125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.16"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="1.05 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.09" length="2.1"/></geometry>
      <material name="blue"/>
    </visual>
  </link>

  <!-- joint 3: elbow, parallel to joint 2, at the end of link 2 -->
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="2.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" velocity="10" effort="2000"/>
  </joint>

  <!-- link 3: l3 = 1.9 m along x; m3 = 1.5 kg at l3/2; in-plane inertia m3 l3^2/12 = 0.45125 -->
  <link name="link3">
    <inertial>
      <origin xyz="0.95 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.45125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.13"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0.95 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="1.9"/></geometry>
      <material name="blue"/>
    </visual>
  </link>

  <!-- end-effector frame: the feature point (c = 0) at the tip of link 3 -->
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/>
    <child link="tip"/>
    <origin xyz="1.9 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tip">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.09"/></geometry>
      <material name="red"/>
    </visual>
  </link>

</robot>
