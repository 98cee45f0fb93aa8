"""Topic names and QoS profiles the nodes share.

Names are relative, as ROS names go: a namespace (``-r __ns:=/left``) moves a whole pair of
nodes, and ``-r old:=new`` remaps any of them. ``/clock`` and ``/diagnostics`` stay global, as
in ROS.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

#: ω in ``joints`` order: what ros2_control's JointGroupVelocityController takes.
COMMAND_TOPIC = 'forward_velocity_controller/commands'
#: θ in ``joints`` order, for a JointGroupPositionController.
POSITION_COMMAND_TOPIC = 'forward_position_controller/commands'
JOINT_STATES_TOPIC = 'joint_states'
#: The controller's virtual trajectory θ_n, ω_n (arm_sim's pliant mode follows it).
JOINT_REFERENCE_TOPIC = 'ik_controller/joint_reference'
#: The controller's obstacles (visualization_msgs/MarkerArray; arm_sim loads them too).
OBSTACLES_TOPIC = 'ik_controller/obstacles'
CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'

#: The 1 kHz loop's topics: reliable, a few messages deep.
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: The publishers of the streams written every step or tick: a reliable writer drops a message
#: a slow reader has not yet acknowledged once its history is full, and a lock-step loop makes
#: 15-20 steps a millisecond. 200 messages (about 10 ms of it) still lost a joint state to a
#: recorder on a loaded machine; 2000 ride out a reader's 0.1 s stall, for about 1 MB a stream.
STREAM = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
#: The last message kept for late subscribers (markers, statuses, the robot description).
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
