# Both nodes on your own arm, from its description package. Copy this file, rename it (say
# my_robot.yaml) and replace the values below with your robot's: the package, the URDF file,
# the joints and the two frames.
#
# Use:  ros2 run trajectory_ik arm_sim --ros-args --params-file my_robot.yaml
#       ros2 run trajectory_ik ik_controller --ros-args --params-file my_robot.yaml
# (from this repository's venv: .venv/bin/arm_sim and .venv/bin/ik_controller take the same
# arguments)
#
# The description package (here my_robot_description) must be installed in a workspace that
# is sourced (source install/setup.bash), so that it is on AMENT_PREFIX_PATH: urdf_path's
# package:// is found through the ament index, and so are the package:// mesh filenames inside
# the URDF. The file must be plain URDF: if your package has only a .urdf.xacro, run xacro
# first (ros2 run xacro xacro my_robot.urdf.xacro > my_robot.urdf) and point urdf_path at the
# result (a plain file path works as well as package://). <gazebo>, <transmission> and
# <ros2_control> blocks may stay in it; the nodes ignore them. Meshes: arm_sim reads OBJ and
# binary STL as they are, and converts COLLADA (.dae), ASCII STL, PLY and glTF to OBJ once,
# keeping the results in ~/.cache/trajectory_ik/meshes ($XDG_CACHE_HOME). ik_controller never
# reads meshes.
#
# Instead of a file, the URDF can come from the robot_description topic (std_msgs/String,
# transient local, as robot_state_publisher publishes it): set urdf_path to '' and leave
# robot_description unset. Both nodes then wait for the URDF on that topic; remap it with
# --ros-args -r robot_description:=/my_robot/robot_description if it lives elsewhere.

# Shared by both nodes ("/**" matches every node). Both must agree on these: the joints in
# the commands are those of the controller, in its order.
/**:
  ros__parameters:
    # The URDF: package://<package>/<path inside the package's share directory>, or a path.
    urdf_path: package://my_robot_description/urdf/my_robot.urdf
    # The controlled joints, in command order: the order of the `joints` of your ros2_control
    # JointGroupVelocityController (forward_velocity_controller). Unset: the movable joints
    # from base_frame to tip_frame, root first. Joints outside the chain (gripper fingers,
    # mimic joints) are never controlled; arm_sim holds them at 0.
    joints:
      - shoulder_pan_joint
      - shoulder_lift_joint
      - elbow_joint
      - wrist_1_joint
      - wrist_2_joint
      - wrist_3_joint
    # The link hand poses are given in (trajectory waypoints, target poses, published poses).
    # Empty: the URDF's root link (often "world").
    base_frame: base_link
    # The hand: the link whose pose follows the waypoints, usually the tool frame on a fixed
    # joint after the last wrist joint (tool0, flange, a TCP frame). Empty: the end of the
    # longest serial chain, which stops before a gripper's fingers.
    tip_frame: tool0

ik_controller:
  ros__parameters:
    control_rate: 1000.0           # [Hz]
    epsilon: 0.02                  # damping of the pseudo-inverse near singularities
    damping: constant              # or manipulability, singular_value: only near them
    # One weight per joint, in `joints` order: heavier joints move less.
    joint_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    # rest_pose: [...]             # unset: the first measured pose (one value per joint)
    pullback_gain: 1.0             # [1/s] pull toward rest_pose (redundant arms only)
    # Also track the hand's orientation. Needs six joints or more for arbitrary poses; a
    # 5-DOF arm follows only the poses its five joints can reach.
    track_orientation: false
    max_linear_speed: 0.25         # [m/s] for ~/target_pose
    joint_state_timeout: 0.1       # [s] stop when /joint_states stalls

arm_sim:
  ros__parameters:
    time_step: 0.001               # [s]
    real_time_factor: 1.0          # 0: as fast as possible
    gravity: [0.0, 0.0, -9.81]
    # Start (and ~/reset) pose [rad or m], in `joints` order. Unset: the middle of each joint's
    # range, which for arms with symmetric limits is often the stretched-out, singular pose:
    # give a bent one.
    initial_positions: [0.0, -1.9, 1.9, -1.57, -1.57, 0.0]
    command_timeout: 0.1           # [s] hold still without commands
    control_mode: velocity
