<?xml version="1.0"?>
<!-- A 3-link planar arm in the vertical x-z plane: one redundant degree of freedom for a 2-D hand position, so the rest-pose pullback is easy to see. Tip frame: tool. -->
<robot name="planar3">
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
      <origin xyz="0.2000 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.000313" ixy="0" ixz="0" iyy="0.013490" iyz="0" izz="0.013490"/>
    </inertial>
    <visual>
      <origin xyz="0.2000 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.4"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.2000 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.4"/></geometry>
    </collision>
  </link>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="60"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="link_2">
    <inertial>
      <origin xyz="0.1750 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.000250" ixy="0" ixz="0" iyy="0.008292" iyz="0" izz="0.008292"/>
    </inertial>
    <visual>
      <origin xyz="0.1750 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.35"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.1750 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.35"/></geometry>
    </collision>
  </link>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="60"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="link_3">
    <inertial>
      <origin xyz="0.1250 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000156" ixy="0" ixz="0" iyy="0.002682" iyz="0" izz="0.002682"/>
    </inertial>
    <visual>
      <origin xyz="0.1250 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.25"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.1250 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.25"/></geometry>
    </collision>
  </link>
  <joint name="joint_tool" type="fixed">
    <parent link="link_3"/>
    <child link="tool"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
