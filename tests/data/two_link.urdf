<?xml version="1.0"?>
<!-- A 2-DOF test arm: two continuous joints about parallel horizontal axes (a vertical planar
     2R arm, so gravity acts; nq = 4 != nv = 2), generic inertias with products and offsets. -->
<robot name="two_link">
  <link name="base"/>
  <joint name="shoulder" type="continuous">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="10" effort="100"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0.3 0.02 0.01" rpy="0.1 0.2 0.3"/>
      <mass value="2.0"/>
      <inertia ixx="0.010" ixy="0.001" ixz="0.0005" iyy="0.060" iyz="0.0002" izz="0.058"/>
    </inertial>
  </link>
  <joint name="elbow" type="continuous">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="10" effort="100"/>
  </joint>
  <link name="fore">
    <inertial>
      <origin xyz="0.25 -0.01 0.015" rpy="-0.2 0.1 0.0"/>
      <mass value="1.2"/>
      <inertia ixx="0.004" ixy="-0.0003" ixz="0.0004" iyy="0.026" iyz="0.0001" izz="0.025"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="fore"/>
    <child link="tool"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
