"""What ik_controller publishes: the command, statuses, paths, waypoints and diagnostics.

The node decides what to say and when; :class:`ControllerOutputs` holds the publishers and
turns values into messages (the command as bytes where the fast writer agrees with rclpy; the
paths only for listeners, since building a Path costs). The per-tick reference topics are
:class:`~trajectory_ik.ros.reference_topics.ReferenceTopics`.
"""
from __future__ import annotations

from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path
import numpy as np
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.ros import names
from trajectory_ik.ros.cdr import float64_array_writer
from trajectory_ik.ros.controller_messages import PathRecorder
from trajectory_ik.ros.controller_messages import waypoint_markers
from trajectory_ik.ros.reference_topics import ReferenceTopics
from trajectory_ik.ros.trajectory_status import STATUS_QOS
from trajectory_ik.ros.trajectory_status import STATUS_TOPIC


class ControllerOutputs:
    """The publishers of one ik_controller node.

    Args:
        node: the node.
        model: the robot model controlled.
        position_interface: commands are positions (``forward_position_controller``), not
            velocities.
        every_tick: publish the reference topics every tick (lock-step), not only to listeners.

    Attributes:
        command_pub: the command's publisher; references: the :class:`ReferenceTopics`;
        path_pubs: ``~/reference_path`` and ``~/executed_path``; paths: their
        :class:`PathRecorder`.
    """

    def __init__(self, node, model: RobotModel, *, position_interface: bool, every_tick: bool):
        self._model = model
        self.position_interface = position_interface
        self.command_pub = node.create_publisher(
            Float64MultiArray,
            names.POSITION_COMMAND_TOPIC if position_interface else names.COMMAND_TOPIC,
            names.STREAM)
        self._command_writer = float64_array_writer(model.dof)   # None: rclpy's way
        self._command_msg = Float64MultiArray()
        self.references = ReferenceTopics(node, model.joint_names, model.base_frame,
                                          every_tick=every_tick)
        self._diagnostics = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS_TOPIC, 10)
        self._status = node.create_publisher(DiagnosticStatus, STATUS_TOPIC, STATUS_QOS)
        self.path_pubs = (node.create_publisher(Path, '~/reference_path', 1),
                          node.create_publisher(Path, '~/executed_path', 1))
        self._markers = node.create_publisher(MarkerArray, '~/waypoint_markers', names.LATCHED)
        self.paths = PathRecorder(model.base_frame)
        self._clock = node.get_clock()

    def command(self, values: np.ndarray) -> None:
        """Publish the joint command: velocities [rad/s], or positions [rad]."""
        if self._command_writer is not None:
            self.command_pub.publish(self._command_writer.serialize(values))
        else:
            self._command_msg.data = values.tolist()
            self.command_pub.publish(self._command_msg)

    def stop(self, hold: Optional[np.ndarray]) -> None:
        """Command a stop: zero velocity, or on a position interface holding at ``hold``."""
        if self.position_interface:
            if hold is not None:
                self.command(self._model.limits.clip(hold))
        else:
            self.command(np.zeros(self._model.dof))

    def statuses(self, statuses: list) -> None:
        """Publish each DiagnosticStatus on ``~/trajectory_status``."""
        for status in statuses:
            self._status.publish(status)

    def waypoints(self, positions: np.ndarray) -> None:
        """Publish a trajectory's waypoints [m] as RViz markers (latched), stamped now."""
        self._markers.publish(waypoint_markers(positions, self._model.base_frame,
                                               self._clock.now().to_msg()))

    def publish_paths(self) -> None:
        """Publish the recent reference and executed paths, to listeners only."""
        for publisher, kind in zip(self.path_pubs, PathRecorder.KINDS):
            if publisher.get_subscription_count():
                path = self.paths.message(kind)
                if path is not None:
                    publisher.publish(path)

    def diagnostics(self, array: DiagnosticArray) -> None:
        """Publish on ``/diagnostics``."""
        self._diagnostics.publish(array)
