# Two arms on one robot: the bundled dual-arm robot (urdf/dual_arm.urdf.xacro), one arm_sim
# with a command group per arm, and one ik_controller per arm.
#
# Use (three terminals; from the venv: .venv/bin/arm_sim and .venv/bin/ik_controller):
#   ros2 run trajectory_ik arm_sim --ros-args --params-file config/dual_arm.yaml
#   ros2 run trajectory_ik ik_controller --ros-args -r __node:=left_ik \
#       -r forward_velocity_controller/commands:=left_arm_controller/commands \
#       --params-file config/dual_arm.yaml
#   ros2 run trajectory_ik ik_controller --ros-args -r __node:=right_ik \
#       -r forward_velocity_controller/commands:=right_arm_controller/commands \
#       --params-file config/dual_arm.yaml
# Each controller then takes trajectories on /left_ik/trajectory and /right_ik/trajectory.
# (python -m trajectory_ik.demo --robot dual_arm runs all three and draws two shapes.)
/**:
  ros__parameters:
    urdf_path: package://trajectory_ik/urdf/dual_arm.urdf.xacro
arm_sim:
  ros__parameters:
    # ros2_control's way: one JointGroupVelocityController per arm, each with its joints;
    # commands on <group>/commands. Movable joints in no group (the torso lift, the head, the
    # fingers) are held, each at held_positions.<joint> (default 0).
    controllers: [left_arm_controller, right_arm_controller]
    left_arm_controller:
      joints: [left_joint_a1, left_joint_a2, left_joint_a3, left_joint_a4, left_joint_a5,
               left_joint_a6, left_joint_a7]
    right_arm_controller:
      joints: [right_joint_a1, right_joint_a2, right_joint_a3, right_joint_a4,
               right_joint_a5, right_joint_a6, right_joint_a7]
    # The groups' joints in controllers order (here each arm's ready pose).
    initial_positions: [0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0,
                        0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0]
    held_positions:
      torso_lift_joint: 0.1
      head_pan_joint: 0.0
left_ik:
  ros__parameters:
    joints: [left_joint_a1, left_joint_a2, left_joint_a3, left_joint_a4, left_joint_a5,
             left_joint_a6, left_joint_a7]
    # Poses in the torso's frame: the chain starts above the torso lift.
    base_frame: torso_link
    tip_frame: left_tool0
right_ik:
  ros__parameters:
    joints: [right_joint_a1, right_joint_a2, right_joint_a3, right_joint_a4, right_joint_a5,
             right_joint_a6, right_joint_a7]
    base_frame: torso_link
    tip_frame: right_tool0
