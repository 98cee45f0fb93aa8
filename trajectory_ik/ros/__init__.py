"""ROS 2: the nodes' parts that know messages, parameters, QoS, bytes and processes.

The nodes are in :mod:`.ik_controller`, :mod:`.arm_sim` and :mod:`.arm_view`, and the
recorder in :mod:`.recorder` (with :mod:`.bag_writer`), each imported by its own process (so
the controller's never loads the simulator, the viewer or rosbags); this package names the
parts they are built from, which tests and other programs use directly.
"""
from trajectory_ik.ros.controller_messages import controller_diagnostics
from trajectory_ik.ros.controller_messages import PathRecorder
from trajectory_ik.ros.controller_messages import waypoint_markers
from trajectory_ik.ros.controller_parameters import ParameterChanges
from trajectory_ik.ros.controller_state import ControllerState
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.ros.joint_state_decoding import JointStateReading
from trajectory_ik.ros.joint_state_input import JointStateInput
from trajectory_ik.ros.lockstep_ticks import LockstepTicks
from trajectory_ik.ros.markers import marker_points
from trajectory_ik.ros.markers import ObstacleMarkers
from trajectory_ik.ros.markers import Shape
from trajectory_ik.ros.measured_joints import MeasuredJoints
from trajectory_ik.ros.obstacle_messages import ObstacleInputs
from trajectory_ik.ros.parameters import ParameterTable
from trajectory_ik.ros.polled_subscriptions import PolledSubscriptions
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.reference_inputs import ReferenceInputs
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import RobotDescription
from trajectory_ik.ros.streamed_targets import target_pose
from trajectory_ik.ros.streamed_targets import target_twist
from trajectory_ik.ros.trajectory_intake import in_base_frame
from trajectory_ik.ros.trajectory_intake import trajectory_from_message
from trajectory_ik.ros.trajectory_intake import TrajectoryIntake
from trajectory_ik.ros.trajectory_status import status_message
from trajectory_ik.ros.trajectory_status import TrajectoryProgress
from trajectory_ik.ros.view_scene import ArmScene

__all__ = [
    'ArmScene', 'ControllerState', 'JointStateDecoder', 'JointStateError', 'JointStateInput',
    'JointStateReading', 'LockstepTicks', 'MeasuredJoints', 'ObstacleInputs', 'ObstacleMarkers',
    'ParameterChanges', 'ParameterTable', 'PathRecorder', 'PolledSubscriptions',
    'ReferenceInputs', 'RobotDescription', 'Shape', 'TrajectoryIntake', 'TrajectoryProgress',
    'controller_diagnostics', 'in_base_frame', 'load_robot_model', 'marker_points', 'run_node',
    'status_message', 'target_pose', 'target_twist', 'trajectory_from_message',
    'waypoint_markers',
]
