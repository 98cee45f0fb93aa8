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
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_time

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
        self._joint_msg = JointState(name=list(joint_names))
        self._pose_msgs = (PoseStamped(), PoseStamped())
        for msg in self._pose_msgs:
            msg.header.frame_id = base_frame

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
        target_stamp = seconds_to_time(now + dt)
        if listening[0]:
            msg = self._joint_msg
            msg.header.stamp = target_stamp
            msg.position = result.theta.tolist()
            msg.velocity = result.omega.tolist()
            self.joint_reference.publish(msg)
        reference_pose, current_pose = self._pose_msgs
        if listening[1]:
            reference_pose.header.stamp = target_stamp
            fill_pose(reference_pose.pose, result.reference.position,
                      result.reference.orientation)
            self.reference_pose.publish(reference_pose)
        if listening[2]:
            hand = result.measured_pose
            current_pose.header.stamp = seconds_to_time(now)
            fill_pose(current_pose.pose, hand.translation,
                      quaternion_from_rotation(hand.rotation))
            self.current_pose.publish(current_pose)
        if listening[3]:
            self.tracking_error.publish(Float64(data=result.tracking_error))
