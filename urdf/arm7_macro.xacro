<?xml version="1.0"?>
<!-- The bundled 7-DOF arm (arm7.urdf) as a xacro macro, for robots with arms on a torso.

     <xacro:arm7 prefix="left_" parent="torso_link" forearm_length="0.4">
       <origin xyz="0 0.3 0.6" rpy="0 0 0"/>
     </xacro:arm7>

     makes joints left_joint_a1 ... left_joint_a7 (spherical shoulder and wrist, elbow in
     between, the masses and limits of arm7), a hand with one finger (left_finger_joint,
     prismatic, 0 to 4 cm) and the tip frame left_tool0. forearm_length [m] is the distance
     from the elbow (joint_a4) to the wrist (joint_a6): 0.4 m in arm7. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="arm7_link" params="name length radius mass material">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <mass value="${mass}"/>
        <inertia ixx="${mass * (3 * radius * radius + length * length) / 12}" ixy="0" ixz="0"
                 iyy="${mass * (3 * radius * radius + length * length) / 12}" iyz="0"
                 izz="${mass * radius * radius / 2}"/>
      </inertial>
      <visual>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
        <material name="${material}"/>
      </visual>
      <collision>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
      </collision>
    </link>
  </xacro:macro>

  <xacro:macro name="arm7_joint" params="name parent child offset axis lower upper velocity effort">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="0 0 ${offset}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${lower}" upper="${upper}" velocity="${velocity}" effort="${effort}"/>
      <dynamics damping="0.5" friction="0.0"/>
    </joint>
  </xacro:macro>

  <xacro:macro name="arm7" params="prefix parent *origin forearm_length:=0.4">
    <xacro:property name="elbow_to_wrist" value="${forearm_length - 0.1845}"/>
    <link name="${prefix}shoulder_mount"/>
    <joint name="${prefix}mount_joint" type="fixed">
      <parent link="${parent}"/>
      <child link="${prefix}shoulder_mount"/>
      <xacro:insert_block name="origin"/>
    </joint>
    <xacro:arm7_link name="${prefix}link_0" length="0.1575" radius="0.09" mass="3.0"
                     material="grey"/>
    <joint name="${prefix}base_joint" type="fixed">
      <parent link="${prefix}shoulder_mount"/>
      <child link="${prefix}link_0"/>
    </joint>
    <xacro:arm7_link name="${prefix}link_1" length="0.2025" radius="0.07" mass="4.0" material="orange"/>
    <xacro:arm7_link name="${prefix}link_2" length="0.2045" radius="0.07" mass="4.0" material="grey"/>
    <xacro:arm7_link name="${prefix}link_3" length="0.2155" radius="0.06" mass="3.0" material="orange"/>
    <xacro:arm7_link name="${prefix}link_4" length="0.1845" radius="0.06" mass="2.7" material="grey"/>
    <xacro:arm7_link name="${prefix}link_5" length="${elbow_to_wrist}" radius="0.05" mass="1.7"
                     material="orange"/>
    <xacro:arm7_link name="${prefix}link_6" length="0.081" radius="0.05" mass="1.8" material="grey"/>
    <xacro:arm7_link name="${prefix}link_7" length="0.045" radius="0.04" mass="0.3" material="orange"/>
    <xacro:arm7_joint name="${prefix}joint_a1" parent="${prefix}link_0" child="${prefix}link_1"
                      offset="0.1575" axis="0 0 1" lower="-2.9671" upper="2.9671" velocity="1.71"
                      effort="320"/>
    <xacro:arm7_joint name="${prefix}joint_a2" parent="${prefix}link_1" child="${prefix}link_2"
                      offset="0.2025" axis="0 1 0" lower="-2.0944" upper="2.0944" velocity="1.71"
                      effort="320"/>
    <xacro:arm7_joint name="${prefix}joint_a3" parent="${prefix}link_2" child="${prefix}link_3"
                      offset="0.2045" axis="0 0 1" lower="-2.9671" upper="2.9671" velocity="1.75"
                      effort="176"/>
    <xacro:arm7_joint name="${prefix}joint_a4" parent="${prefix}link_3" child="${prefix}link_4"
                      offset="0.2155" axis="0 1 0" lower="-2.0944" upper="2.0944" velocity="2.27"
                      effort="176"/>
    <xacro:arm7_joint name="${prefix}joint_a5" parent="${prefix}link_4" child="${prefix}link_5"
                      offset="0.1845" axis="0 0 1" lower="-2.9671" upper="2.9671" velocity="2.44"
                      effort="110"/>
    <xacro:arm7_joint name="${prefix}joint_a6" parent="${prefix}link_5" child="${prefix}link_6"
                      offset="${elbow_to_wrist}" axis="0 1 0" lower="-2.0944" upper="2.0944"
                      velocity="3.14" effort="40"/>
    <xacro:arm7_joint name="${prefix}joint_a7" parent="${prefix}link_6" child="${prefix}link_7"
                      offset="0.081" axis="0 0 1" lower="-3.0543" upper="3.0543" velocity="3.14"
                      effort="40"/>
    <link name="${prefix}tool0"/>
    <joint name="${prefix}joint_tool0" type="fixed">
      <parent link="${prefix}link_7"/>
      <child link="${prefix}tool0"/>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
    </joint>
    <link name="${prefix}finger_link">
      <inertial>
        <origin xyz="0 0 0.02" rpy="0 0 0"/>
        <mass value="0.1"/>
        <inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="1e-5"/>
      </inertial>
      <visual>
        <origin xyz="0 0 0.02" rpy="0 0 0"/>
        <geometry><box size="0.01 0.02 0.04"/></geometry>
        <material name="grey"/>
      </visual>
    </link>
    <joint name="${prefix}finger_joint" type="prismatic">
      <parent link="${prefix}link_7"/>
      <child link="${prefix}finger_link"/>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="0.0" upper="0.04" velocity="0.1" effort="20"/>
    </joint>
  </xacro:macro>
</robot>
