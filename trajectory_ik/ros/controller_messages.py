"""The messages ik_controller publishes besides its command, built from what a tick produced.

ROS message types only, no node: the node decides when to publish; these build the content.
"""
from __future__ import annotations

from typing import Optional
from typing import Union

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.ros.cdr import path_writer
from trajectory_ik.ros.controller_state import ControllerState
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_time

#: The RViz paths keep one pose per this many ticks, the last PATH_LENGTH of them (10 s at
#: 1 kHz): converting a long Path costs rclpy milliseconds.
PATH_EVERY = 20
PATH_LENGTH = 500
#: Waypoints shown at most (evenly picked).
MARKER_POINTS = 500


class PathRecorder:
    """The reference and the measured hand as two nav_msgs/Path, for RViz.

    The poses are kept in NumPy rings and a path is written straight to its serialized form
    (:class:`~trajectory_ik.ros.cdr.PathWriter`): a Path message of 500 poses took rclpy
    4 ms to build and convert, a stall of the 1 kHz tick every time a viewer listened.

    Args:
        frame_id: the frame of the poses (base_frame).
        length: poses kept per path (the newest).
    """

    KINDS = ('reference', 'executed')

    def __init__(self, frame_id: str, length: int = PATH_LENGTH):
        self.frame_id = frame_id
        self.length = length
        self._stamps = np.zeros(length)
        self._positions = np.zeros((len(self.KINDS), length, 3))
        self._orientations = np.zeros((len(self.KINDS), length, 4))
        self._added = 0
        self._writer = path_writer(frame_id)   # None: rclpy's own conversion

    def __len__(self) -> int:
        """How many poses each path holds."""
        return min(self._added, self.length)

    def add(self, stamp: float, reference, measured_pose) -> None:
        """Record r_n (a HandState) and the measured hand f(q_n) (pin.SE3), both at ``stamp``."""
        k = self._added % self.length
        self._stamps[k] = stamp
        self._positions[0, k] = reference.position
        self._orientations[0, k] = reference.orientation
        self._positions[1, k] = measured_pose.translation
        self._orientations[1, k] = quaternion_from_rotation(measured_pose.rotation)
        self._added += 1

    def poses(self, kind: str) -> tuple:
        """(stamps (N,) [s], positions (N, 3) [m], xyzw orientations (N, 4)), oldest first."""
        order = (np.arange(len(self)) + max(self._added - self.length, 0)) % self.length
        row = self.KINDS.index(kind)
        return (self._stamps[order], self._positions[row, order],
                self._orientations[row, order])

    def message(self, kind: str) -> Union[bytes, Path, None]:
        """The ``'reference'`` or ``'executed'`` path as ``Publisher.publish`` takes it.

        Serialized, or a Path message where the shortcut disagrees with rclpy; None while empty.
        """
        if not len(self):
            return None
        stamps, positions, orientations = self.poses(kind)
        if self._writer is not None:
            return self._writer.serialize(stamps, positions, orientations)
        path = Path()
        for stamp, position, orientation in zip(stamps, positions, orientations):
            pose = PoseStamped()
            pose.header.frame_id = self.frame_id
            pose.header.stamp = seconds_to_time(max(float(stamp), 0.0))
            fill_pose(pose.pose, position, orientation)
            path.poses.append(pose)
        path.header = path.poses[-1].header
        return path


def waypoint_markers(positions: np.ndarray, frame_id: str, stamp) -> MarkerArray:
    """Spheres at (at most MARKER_POINTS of) the waypoints and a line through them."""
    picked = np.unique(np.linspace(0, len(positions) - 1,
                                   min(len(positions), MARKER_POINTS)).astype(int))
    points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in positions[picked]]
    spheres = Marker(type=Marker.SPHERE_LIST, action=Marker.ADD, ns='waypoints', id=0,
                     points=points)
    spheres.scale.x = spheres.scale.y = spheres.scale.z = 0.01
    spheres.color.r, spheres.color.g, spheres.color.b, spheres.color.a = 1.0, 0.5, 0.0, 1.0
    line = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns='waypoints', id=1,
                  points=points)
    line.scale.x = 0.002
    line.color.r, line.color.g, line.color.b, line.color.a = 0.6, 0.6, 0.6, 0.8
    for marker in (spheres, line):
        marker.header.frame_id = frame_id
        marker.header.stamp = stamp
        marker.pose.orientation.w = 1.0
    return MarkerArray(markers=[Marker(action=Marker.DELETEALL, ns='waypoints'), spheres, line])


class TickTimes:
    """Durations of the control ticks since they were last taken: count, mean, longest."""

    def __init__(self):
        self.count, self.total, self.longest = 0, 0.0, 0.0

    def add(self, seconds: float) -> None:
        """Count one tick of ``seconds``."""
        self.count += 1
        self.total += seconds
        if seconds > self.longest:
            self.longest = seconds

    def take(self) -> tuple:
        """(mean, longest) [s] since the last take, and start afresh."""
        mean, longest = self.total / max(self.count, 1), self.longest
        self.count, self.total, self.longest = 0, 0.0, 0.0
        return mean, longest


def controller_diagnostics(state: ControllerState, robot_name: str, *, stamp,
                           joint_state_timeout: float, last_warning: str, tick_times: tuple,
                           timer_ticks: int, missed_periods: int, result=None,
                           extra: Optional[dict] = None) -> DiagnosticArray:
    """The /diagnostics message of ik_controller.

    Args:
        state: the controller's state.
        robot_name: the hardware id.
        stamp: the header stamp (a builtin_interfaces Time).
        joint_state_timeout: [s], for the stale state's message.
        last_warning: the newest warning ('' if none).
        tick_times: (mean, longest) tick duration [s].
        timer_ticks: timer periods since start.
        missed_periods: timer periods skipped since start.
        result: the last :class:`~trajectory_ik.core.tick_result.TickResult`, if any.
        extra: more key-value pairs (the closest collision pair, say).
    """
    level, message = state.diagnostic(joint_state_timeout)
    if result is not None and result.locked_joints and level == DiagnosticStatus.OK:
        level, message = DiagnosticStatus.WARN, f'{state.value}: joints at a position limit'
    values = {'state': state.value, 'last_warning': last_warning,
              'tick_time_mean_ms': f'{1e3 * tick_times[0]:.4f}',
              'tick_time_max_ms': f'{1e3 * tick_times[1]:.4f}',
              'timer_ticks': str(timer_ticks), 'missed_periods': str(missed_periods)}
    if result is not None:
        values.update({
            'smallest_singular_value': f'{result.smallest_singular_value:.6g}',
            'manipulability': f'{result.manipulability:.6g}',
            'damping_in_use': f'{result.damping:.6g}',
            'tracking_error_m': f'{result.tracking_error:.6g}',
            'velocity_scale': f'{result.velocity_scale:.4f}',
            'reference_residual_m': f'{result.reference_residual:.6g}'})
    values.update(extra or {})
    status = DiagnosticStatus(name='ik_controller: tracking', hardware_id=robot_name,
                              level=level, message=message,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
