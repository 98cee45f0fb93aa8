<?xml version="1.0"?>
<!-- The note's section 7.2 arm: two 0.5 m links of 1 kg each, moving in the vertical x-z plane (joint axes along y). Tip frame: tool. -->
<robot name="planar2">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.9 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="60"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="link_1">
    <inertial>
      <origin xyz="0.2500 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.000313" ixy="0" ixz="0" iyy="0.020990" iyz="0" izz="0.020990"/>
    </inertial>
    <visual>
      <origin xyz="0.2500 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.5"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.2500 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.5"/></geometry>
    </collision>
  </link>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="60"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="link_2">
    <inertial>
      <origin xyz="0.2500 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.000313" ixy="0" ixz="0" iyy="0.020990" iyz="0" izz="0.020990"/>
    </inertial>
    <visual>
      <origin xyz="0.2500 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.5"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.2500 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.5"/></geometry>
    </collision>
  </link>
  <joint name="joint_tool" type="fixed">
    <parent link="link_2"/>
    <child link="tool"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
