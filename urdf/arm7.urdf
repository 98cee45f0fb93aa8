<?xml version="1.0"?>
<!-- A redundant 7-DOF arm with the kinematics, masses and limits of a 14 kg-payload
     industrial lightweight arm (spherical shoulder and wrist, elbow in between).
     Primitive geometry only. Tip frame: tool0. -->
<robot name="arm7">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="orange"><color rgba="1.0 0.45 0.0 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.0788" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.02046" ixy="0" ixz="0" iyy="0.02046" iyz="0" izz="0.02025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0788" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.1575"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0788" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.1575"/></geometry>
    </collision>
  </link>
  <joint name="joint_a1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" velocity="1.71" effort="320"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_1">
    <inertial>
      <origin xyz="0 0 0.1013" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01857" ixy="0" ixz="0" iyy="0.01857" iyz="0" izz="0.00980"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1013" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2025"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1013" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2025"/></geometry>
    </collision>
  </link>
  <joint name="joint_a2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.2025" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" velocity="1.71" effort="320"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_2">
    <inertial>
      <origin xyz="0 0 0.1022" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01884" ixy="0" ixz="0" iyy="0.01884" iyz="0" izz="0.00980"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1022" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2045"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1022" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2045"/></geometry>
    </collision>
  </link>
  <joint name="joint_a3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.2045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" velocity="1.75" effort="176"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_3">
    <inertial>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.01431" ixy="0" ixz="0" iyy="0.01431" iyz="0" izz="0.00540"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2155"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2155"/></geometry>
    </collision>
  </link>
  <joint name="joint_a4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" velocity="2.27" effort="176"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_4">
    <inertial>
      <origin xyz="0 0 0.0922" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01009" ixy="0" ixz="0" iyy="0.01009" iyz="0" izz="0.00486"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0922" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1845"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0922" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1845"/></geometry>
    </collision>
  </link>
  <joint name="joint_a5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.1845" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" velocity="2.44" effort="110"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_5">
    <inertial>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.00764" ixy="0" ixz="0" iyy="0.00764" iyz="0" izz="0.00213"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.2155"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.2155"/></geometry>
    </collision>
  </link>
  <joint name="joint_a6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" velocity="3.14" effort="40"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_6">
    <inertial>
      <origin xyz="0 0 0.0405" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.00211" ixy="0" ixz="0" iyy="0.00211" iyz="0" izz="0.00225"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0405" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.0810"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0405" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.0810"/></geometry>
    </collision>
  </link>
  <joint name="joint_a7" type="revolute">
    <parent link="link_6"/>
    <child link="link_7"/>
    <origin xyz="0 0 0.081" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543" upper="3.0543" velocity="3.14" effort="40"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="link_7">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00017" ixy="0" ixz="0" iyy="0.00017" iyz="0" izz="0.00024"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.0450"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.0450"/></geometry>
    </collision>
  </link>
  <joint name="joint_tool0" type="fixed">
    <parent link="link_7"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
