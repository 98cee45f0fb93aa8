"""The controller's reference topics: θ_n and ω_n, r_n, the measured hand and the error.

Built and published only while someone listens (each message costs a good part of a 1 kHz
tick). Who listens is looked up every LISTENERS_CHECK_S on a timer-driven node, and every
tick in lock-step, where arm_sim's pliant mode waits for the joint reference of each step.
"""
from __future__ import annotations

import math
import time

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.ros import names
from trajectory_ik.ros.cdr import float64_message
from trajectory_ik.ros.cdr import float64_writing_agrees
from trajectory_ik.ros.cdr import joint_state_writer
from trajectory_ik.ros.cdr import pose_stamped_writer
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_stamp

#: How often a timer-driven node looks up who listens [s].
LISTENERS_CHECK_S = 0.1


class ReferenceTopics:
    """``~/joint_reference``, ``~/reference_pose``, ``~/current_pose``, ``~/tracking_error``.

    Args:
        node: the controller node (publishers are made on it).
        joint_names: the controlled joints, command order.
        base_frame: the frame of the poses.
        every_tick: look up listeners every tick (lock-step).
    """

    def __init__(self, node, joint_names, base_frame: str, *, every_tick: bool):
        self.joint_reference = node.create_publisher(JointState, '~/joint_reference',
                                                     names.STREAM)
        self.reference_pose = node.create_publisher(PoseStamped, '~/reference_pose', names.STREAM)
        self.current_pose = node.create_publisher(PoseStamped, '~/current_pose', names.STREAM)
        self.tracking_error = node.create_publisher(Float64, '~/tracking_error', names.STREAM)
        self._every_tick = every_tick
        self._listening, self._checked = (0, 0, 0, 0), -math.inf
        # Serialized straight from the arrays (rclpy's messages cost 90 µs a tick for the
        # four); each writer is None where rclpy reads its bytes otherwise, and the messages
        # below are used instead.
        self._joint_writer = joint_state_writer(list(joint_names), effort=False)
        self._pose_writer = pose_stamped_writer(base_frame)
        self._float64_bytes = float64_writing_agrees()
        self._joint_msg = JointState(name=list(joint_names))
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = base_frame

    def listening(self) -> tuple:
        """Subscriber counts of the four topics, in the order above."""
        now = time.monotonic()
        if self._every_tick or now >= self._checked + LISTENERS_CHECK_S:
            self._checked = now
            self._listening = tuple(publisher.get_subscription_count() for publisher in (
                self.joint_reference, self.reference_pose, self.current_pose,
                self.tracking_error))
        return self._listening

    def publish(self, now: float, dt: float, result) -> None:
        """Publish what a tick at ``now`` [s] produced (a TickResult), to listeners only."""
        listening = self.listening()
        if not any(listening):
            return
        # θ_{n+1} and r_{n+1} are targets for the end of this period: stamped so.
        target_stamp = seconds_to_stamp(now + dt)
        if listening[0]:
            self.joint_reference.publish(self._joint_state(target_stamp, result))
        if listening[1]:
            self.reference_pose.publish(self._pose(target_stamp, result.reference.position,
                                                   result.reference.orientation))
        if listening[2]:
            hand = result.measured_pose
            self.current_pose.publish(self._pose(seconds_to_stamp(now), hand.translation,
                                                 quaternion_from_rotation(hand.rotation)))
        if listening[3]:
            error = float(result.tracking_error)
            self.tracking_error.publish(float64_message(error) if self._float64_bytes
                                        else Float64(data=error))

    def _joint_state(self, stamp: tuple, result):
        if self._joint_writer is not None:
            return self._joint_writer.serialize(*stamp, result.theta, result.omega)
        msg = self._joint_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.position = result.theta.tolist()
        msg.velocity = result.omega.tolist()
        return msg

    def _pose(self, stamp: tuple, position, orientation):
        if self._pose_writer is not None:
            return self._pose_writer.serialize(*stamp, position, orientation)
        msg = self._pose_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        fill_pose(msg.pose, position, orientation)
        return msg
