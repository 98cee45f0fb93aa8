"""What ik_controller publishes: the command, statuses, paths, waypoints, diagnostics, references.

The node decides what to say and when; :class:`ControllerOutputs` holds the publishers and
turns values into messages (the command as bytes where the fast writer agrees with rclpy; the
paths only for listeners, since building a Path costs). The messages besides the command are
built from what a tick produced by the functions here (:func:`controller_diagnostics`,
:func:`waypoint_markers`, :class:`PathRecorder`). :class:`ReferenceTopics` publishes θ_n and
ω_n every tick (arm_sim's pliant mode follows them step by step), and r_n, the measured hand
and the error at ``reference_rate``, each only while someone listens: who listens is looked
up every ``LISTENERS_CHECK_S`` on a timer-driven node, and every tick in lock-step, where
arm_sim's pliant mode waits for the joint reference of each step.

The command, the joint reference and the paths are written as bytes straight from the arrays
(:mod:`trajectory_ik.ros.cdr`): every tick (or, for a path of 500 poses, twice a second in one
go) rclpy's messages would take a part of the 1 kHz tick that makes it late. The poses and the
error at 100 Hz are rclpy's messages: they cost the loop nothing measurable
(docs/performance.md, section 12).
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
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.ros import names
from trajectory_ik.ros.cdr import float64_array_messages
from trajectory_ik.ros.cdr import joint_state_messages
from trajectory_ik.ros.cdr import path_messages
from trajectory_ik.ros.conversions import pose_stamped
from trajectory_ik.ros.conversions import seconds_to_stamp
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.ik_controller.state import ControllerState
from trajectory_ik.ros.ik_controller.status import STATUS_QOS
from trajectory_ik.ros.ik_controller.status import STATUS_TOPIC
from trajectory_ik.ros.listeners import Listeners
from trajectory_ik.ros.listeners import LISTENERS_CHECK_S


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
        self.length = length
        self._stamps = np.zeros(length)
        self._positions = np.zeros((len(self.KINDS), length, 3))
        self._orientations = np.zeros((len(self.KINDS), length, 4))
        self._added = 0
        self._path_message = path_messages(frame_id)   # bytes, or rclpy's message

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
        return self._path_message(*self.poses(kind)) if len(self) else None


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


def avoidance_diagnostics(avoidance) -> dict:
    """The /diagnostics key-values of a collision avoidance (an AvoidanceBuild)."""
    if not avoidance.settings.collision_avoidance:
        return {'collision_avoidance': 'off'}
    if not avoidance.ready:
        model = (f'failed: {avoidance.error}' if avoidance.error else
                 f'building ({avoidance.building_for():.1f} s so far)')
        return {'collision_avoidance': 'on', 'collision_model': model}
    closest = avoidance.closest
    within = f'none within {avoidance.settings.influence_distance:g} m'
    return {'collision_avoidance': 'on',
            'closest_collision_pair': f'{closest.body_a} – {closest.body_b}' if closest
            else within,
            'closest_collision_distance_m': f'{closest.distance:.6g}' if closest else '',
            'collision_pairs_within_influence': str(avoidance.active_pairs),
            'collision_constrained': str(avoidance.constrained).lower()}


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


class ReferenceTopics:
    """``~/joint_reference``, ``~/reference_pose``, ``~/current_pose``, ``~/tracking_error``.

    Args:
        node: the controller node (publishers are made on it).
        joint_names: the controlled joints, command order.
        base_frame: the frame of the poses.
        every_tick: look up listeners every tick (lock-step).
        pose_every: publish the poses and the error every this many ticks.
    """

    def __init__(self, node, joint_names, base_frame: str, *, every_tick: bool,
                 pose_every: int = 1):
        self.joint_reference = node.create_publisher(JointState, '~/joint_reference',
                                                     names.STREAM)
        self.reference_pose = node.create_publisher(PoseStamped, '~/reference_pose', names.STREAM)
        self.current_pose = node.create_publisher(PoseStamped, '~/current_pose', names.STREAM)
        self.tracking_error = node.create_publisher(Float64, '~/tracking_error', names.STREAM)
        #: Whether the four topics have listeners, in the order above.
        self.listening = Listeners(
            (self.joint_reference, self.reference_pose, self.current_pose, self.tracking_error),
            0.0 if every_tick else LISTENERS_CHECK_S)
        self._pose_every = max(1, int(pose_every))
        self._ticks = 0
        self._joint_state = joint_state_messages(list(joint_names), effort=False)
        self._base_frame = base_frame

    def publish(self, now: float, dt: float, result, reference_at=None) -> None:
        """Publish what a tick at ``now`` [s] produced (a TickResult), to listeners only.

        ``reference_at(t)`` samples the reference where the tick aimed elsewhere (a loop that
        answers late: its target is ahead), so that ``~/reference_pose`` is r(now + dt), dt
        being the period the tick planned for.
        """
        listening = self.listening()
        poses_due = self._ticks % self._pose_every == 0
        self._ticks += 1
        if not any(listening):
            return
        # θ_{n+1} and r_{n+1} are targets for the end of this period: stamped so.
        if listening[0]:
            self.joint_reference.publish(self._joint_state(*seconds_to_stamp(now + dt),
                                                           result.theta, result.omega))
        if not poses_due:
            return
        if listening[1]:
            reference = result.reference
            if reference_at is not None and abs(result.target_time - (now + dt)) > 1e-9:
                reference = reference_at(now + dt)
            self.reference_pose.publish(pose_stamped(
                self._base_frame, seconds_to_time(now + dt), reference.position,
                reference.orientation))
        if listening[2]:
            hand = result.measured_pose
            self.current_pose.publish(pose_stamped(
                self._base_frame, seconds_to_time(now), hand.translation,
                quaternion_from_rotation(hand.rotation)))
        if listening[3]:
            self.tracking_error.publish(Float64(data=float(result.tracking_error)))


class ControllerOutputs:
    """The publishers of one ik_controller node.

    Args:
        node: the node.
        model: the robot model controlled.
        position_interface: commands are positions (``forward_position_controller``), not
            velocities.
        every_tick: publish the reference topics every tick (lock-step), not only to listeners.
        pose_every: publish the reference poses and the error every this many ticks.

    Attributes:
        command_pub: the command's publisher; references: the :class:`ReferenceTopics`;
        path_pubs: ``~/reference_path`` and ``~/executed_path``; paths: their
        :class:`PathRecorder`.
    """

    def __init__(self, node, model: RobotModel, *, position_interface: bool, every_tick: bool,
                 pose_every: int = 1):
        self._model = model
        self.position_interface = position_interface
        self.command_pub = node.create_publisher(
            Float64MultiArray,
            names.POSITION_COMMAND_TOPIC if position_interface else names.COMMAND_TOPIC,
            names.STREAM)
        self._command_message = float64_array_messages(model.dof)   # bytes, or rclpy's
        self.references = ReferenceTopics(node, model.joint_names, model.base_frame,
                                          every_tick=every_tick, pose_every=pose_every)
        self._diagnostics = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS_TOPIC, 10)
        self._status = node.create_publisher(DiagnosticStatus, STATUS_TOPIC, STATUS_QOS)
        self.path_pubs = (node.create_publisher(Path, '~/reference_path', 1),
                          node.create_publisher(Path, '~/executed_path', 1))
        self._markers = node.create_publisher(MarkerArray, '~/waypoint_markers', names.LATCHED)
        self.paths = PathRecorder(model.base_frame)
        self._clock = node.get_clock()

    def command(self, values: np.ndarray) -> None:
        """Publish the joint command: velocities [rad/s], or positions [rad]."""
        self.command_pub.publish(self._command_message(values))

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
