<?xml version="1.0"?>
<!-- A dual-arm robot: two 7-DOF arms (arm7_macro.xacro) on a torso that lifts, on a base,
     with a head that pans. 19 movable joints: torso_lift_joint (prismatic, 0 to 0.4 m),
     head_pan_joint, left_joint_a1..a7, right_joint_a1..a7, left_finger_joint and
     right_finger_joint. Tip frames: left_tool0, right_tool0. Each arm is a chain in the
     middle of the tree, as on real dual-arm robots.

     Argument: forearm_length [m] (default 0.4), the arms' elbow-to-wrist distance:
       xacro dual_arm.urdf.xacro forearm_length:=0.5 -->
<robot name="dual_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="forearm_length" default="0.4"/>
  <xacro:include filename="arm7_macro.xacro"/>
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="orange"><color rgba="1.0 0.45 0.0 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.3 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="1.133" ixy="0" ixz="0" iyy="1.5" iyz="0" izz="2.033"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.3"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.6 0.5 0.3"/></geometry>
    </collision>
  </link>
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_link"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.4" velocity="0.1" effort="2000"/>
    <dynamics damping="10.0" friction="0.0"/>
  </joint>
  <link name="torso_link">
    <inertial>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.65" ixy="0" ixz="0" iyy="0.5625" iyz="0" izz="0.3125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.3 0.4 0.6"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.3 0.4 0.6"/></geometry>
    </collision>
  </link>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_link"/>
    <child link="head_link"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" velocity="1.0" effort="20"/>
  </joint>
  <link name="head_link">
    <inertial>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><sphere radius="0.1"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
  <link name="camera_link"/>
  <joint name="camera_joint" type="fixed">
    <parent link="head_link"/>
    <child link="camera_link"/>
    <origin xyz="0.1 0 0.12" rpy="0 0 0"/>
  </joint>

  <xacro:arm7 prefix="left_" parent="torso_link" forearm_length="$(arg forearm_length)">
    <origin xyz="0 0.3 0.6" rpy="0 0 0"/>
  </xacro:arm7>
  <xacro:arm7 prefix="right_" parent="torso_link" forearm_length="$(arg forearm_length)">
    <origin xyz="0 -0.3 0.6" rpy="0 0 0"/>
  </xacro:arm7>
</robot>
