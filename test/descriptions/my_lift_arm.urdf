<?xml version="1.0" encoding="UTF-8"?>
<!-- A test fixture, written by hand in the shape of a CAD-exported description (the kind
     an exporter plug-in writes, then edited): a 5-DOF arm on a vertical lift. A continuous
     waist, a prismatic lift in the chain, shoulder and elbow pitch, a wrist roll and a tool
     frame on a fixed joint; a camera on a fixed mount beside the lift. Five joints cannot
     reach every 6-D pose. Meshes in every format such files come with: STL in millimetres
     (scale="0.001 0.001 0.001"), ASCII STL, PLY, GLB, OBJ, COLLADA, through package:// and
     one path relative to this file (../meshes/...), package my_lift_arm_description. The
     tests generate the meshes. -->
<robot name="my_lift_arm">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/base_link.STL" scale="0.001 0.001 0.001"/>
      </geometry>
      <material name="">
        <color rgba="0.79 0.82 0.93 1"/>
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/base_link.STL" scale="0.001 0.001 0.001"/>
      </geometry>
    </collision>
  </link>
  <link name="turret_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/turret_link.ply"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/turret_link_ascii.stl"/>
      </geometry>
    </collision>
  </link>
  <joint name="waist_joint" type="continuous">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="turret_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="40" velocity="1.5"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="carriage_link">
    <inertial>
      <origin xyz="0.03 0 0.02" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/carriage_link.glb"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/carriage_link.obj"/>
      </geometry>
    </collision>
  </link>
  <joint name="lift_joint" type="prismatic">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="turret_link"/>
    <child link="carriage_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.35" effort="300" velocity="0.25"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.14 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.009" iyz="0" izz="0.009"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/upper_arm_link.dae"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/upper_arm_link.STL" scale="0.001 0.001 0.001"/>
      </geometry>
    </collision>
  </link>
  <joint name="shoulder_joint" type="revolute">
    <origin xyz="0.06 0 0.05" rpy="0 0 0"/>
    <parent link="carriage_link"/>
    <child link="upper_arm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="1.8" effort="60" velocity="1.5"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="0.11 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/forearm_link.dae"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/forearm_link.dae"/>
      </geometry>
    </collision>
  </link>
  <joint name="elbow_joint" type="revolute">
    <origin xyz="0.28 0 0" rpy="0 0 0"/>
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="2.4" effort="30" velocity="2.0"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <link name="wrist_link">
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="../meshes/wrist_link.obj"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="../meshes/wrist_link.obj"/>
      </geometry>
    </collision>
  </link>
  <joint name="wrist_roll_joint" type="revolute">
    <origin xyz="0.22 0 0" rpy="0 0 0"/>
    <parent link="forearm_link"/>
    <child link="wrist_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="8" velocity="3.0"/>
    <dynamics damping="0.01" friction="0"/>
  </joint>
  <link name="tool_link"/>
  <joint name="tool_joint" type="fixed">
    <origin xyz="0.07 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="wrist_link"/>
    <child link="tool_link"/>
  </joint>
  <link name="camera_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.00005" ixy="0" ixz="0" iyy="0.00005" iyz="0" izz="0.00005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://my_lift_arm_description/meshes/camera_link.STL" scale="0.001 0.001 0.001"/>
      </geometry>
    </visual>
  </link>
  <joint name="camera_joint" type="fixed">
    <origin xyz="-0.05 0 0.3" rpy="0 0.5 0"/>
    <parent link="turret_link"/>
    <child link="camera_link"/>
  </joint>
</robot>
