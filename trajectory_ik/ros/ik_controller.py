"""The ``ik_controller`` node: hand waypoints in, joint velocity commands out (DESIGN.md §3).

Thin ROS glue around :class:`tracking_controller.TrackingController`: parameters, topics, timing.
"""
from __future__ import annotations

import collections
import math
import sys
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
import rclpy
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.tracking_controller import ControllerSettings
from trajectory_ik.core.tracking_controller import quaternion_from_rotation
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.core.trajectory import TrajectoryError
from trajectory_ik.ros import parameters as ros_params
from trajectory_ik.ros import serialized_io
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.parameters import Spec
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.trajectory_intake import BackgroundLoader
from trajectory_ik.ros.trajectory_intake import waypoints_from_message

COMMAND_TOPIC = '/forward_velocity_controller/commands'
POSITION_COMMAND_TOPIC = '/forward_position_controller/commands'
# The RViz paths: one pose per PATH_EVERY ticks, the last PATH_LENGTH of them (10 s at 1 kHz),
# published every PATH_PERIOD_S to subscribers only. rclpy converts a Path of 500 poses in about
# 3.5 ms; more often or longer, that would cost a 1 kHz loop periods.
PATH_LENGTH = 500
PATH_EVERY = 20
PATH_PERIOD_S = 0.5
LISTENERS_CHECK_S = 0.1       # how often the timer looks up who listens to the optional topics
MARKER_POINTS = 500           # waypoints shown at most (evenly picked)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LOG_THROTTLE_S = 2.0
# Trajectories with more points are converted in a worker thread (the loop keeps its rate)
# and switched to this long after receipt at the earliest [s].
BACKGROUND_POINTS = 200
BACKGROUND_MARGIN_S = 0.05
# The virtual hand this far from its reference, not for want of speed: out of reach [m].
REACH_TOLERANCE_M = 1e-3
# Measured joints this far from θ_n (or stamps this far back) mean the arm was reset or
# moved by someone else: restart from the measured pose [rad, s].
RESYNC_JOINT_JUMP_RAD = 0.5
RESYNC_TIME_JUMP_S = 0.5
# Lock-step: joint states missing this long (wall time) mean the simulator is gone [s].
LOCKSTEP_SILENCE_S = 1.0


def controller_specs(dof: int) -> dict:
    """The run-time parameters of the controller (after the robot is known)."""
    positive = ros_params.finite_at_least(0.0, strict=True)
    non_negative = ros_params.finite_at_least(0.0)
    return {
        'control_rate': Spec(1000.0, 'control ticks per second [Hz]', read_only=True,
                             low=1.0, high=10000.0, check=positive),
        'command_interface': Spec('velocity', 'velocity: ω on /forward_velocity_controller/'
                                  'commands; position: θ on /forward_position_controller/'
                                  'commands (JointGroupPositionController)', read_only=True,
                                  check=ros_params.one_of('velocity', 'position')),
        'lockstep': Spec(False, 'tick once per received /joint_states message (stamped in '
                         'simulation time) instead of on a timer: deterministic closed loops '
                         'with arm_sim lockstep', read_only=True),
        'epsilon': Spec(0.02, 'Tikhonov damping ε of §4 (largest damping for adaptive modes)',
                        low=0.0, high=10.0, check=non_negative),
        'damping': Spec('constant', 'damping mode: constant | manipulability | singular_value',
                        check=ros_params.one_of('constant', 'manipulability', 'singular_value'),
                        constraints='constant, manipulability or singular_value'),
        'damping_threshold': Spec(0.01, 'w₀ (manipulability) or σ₀ (singular_value): damping '
                                  'fades out above it', low=0.0, high=100.0, check=positive),
        'joint_weights': Spec([1.0] * dof, 'joint weights W_ii of §6, one per joint, > 0; '
                              'heavier joints move less', check=ros_params.finite_array(
                                  dof, positive=True)),
        'rest_pose': Spec(Parameter.Type.DOUBLE_ARRAY, 'rest pose θ_normal of §5 [rad], one '
                          'per joint; unset: the first measured pose'),
        'pullback_gain': Spec(1.0, 'rest-pose pullback gain k_pb of §5 [1/s]', low=0.0,
                              high=1000.0, check=non_negative),
        'model_correction': Spec(True, 'Δr against the model hand f(θ_n) (no drift); false: '
                                 "the note's literal r_{n+1} − r_n"),
        'joint_feedback_gain': Spec(10.0, 'K_q [1/s]: ω += K_q (θ_n − q_n)', low=0.0,
                                    high=10000.0, check=non_negative),
        'track_orientation': Spec(False, 'also track the hand orientation (6-D task)'),
        'max_linear_speed': Spec(0.25, 'speed limit for ~/target_pose [m/s]', low=0.0,
                                 high=100.0, check=positive),
        'max_linear_acceleration': Spec(2.0, 'acceleration limit for ~/target_pose [m/s²]',
                                        low=0.0, high=1000.0, check=positive),
        'max_angular_speed': Spec(1.0, 'rotation speed limit for ~/target_pose [rad/s]',
                                  low=0.0, high=100.0, check=positive),
        'orientation_weight': Spec(1.0, 'weight of orientation against position errors when '
                                   'both cannot be met [m/rad]; < 1 favours position',
                                   low=0.0, high=1000.0, check=positive),
        'correction_gain': Spec(0.5, "share of the virtual hand's distance to the reference "
                                'closed each tick (1: dead-beat; < 1 tolerates late ticks)',
                                low=0.0, high=1.0, check=ros_params.finite_at_least(
                                    0.0, strict=True)),
        'max_joint_acceleration': Spec(20.0, 'largest change of the joint velocity targets '
                                       '[rad/s²]', low=0.0, high=1e6, check=positive),
        'max_hand_speed': Spec(1.5, 'the hand closes its distance to the reference at no '
                               'more than this (Δr clamped per tick) [m/s]', low=0.0,
                               high=100.0, check=positive),
        'max_hand_acceleration': Spec(5.0, 'a far reference is approached at a speed the '
                                      'hand can brake from at this deceleration [m/s²]',
                                      low=0.0, high=1000.0, check=positive),
        'max_hand_angular_speed': Spec(3.0, 'likewise for the orientation error [rad/s]',
                                       low=0.0, high=1000.0, check=positive),
        'settings_blend_time': Spec(0.25, 'changes of the settings above are cross-faded in '
                                    'over this time, so commands never jump [s]; 0: at once',
                                    low=0.0, high=60.0, check=non_negative),
        'max_start_delay': Spec(60.0, 'trajectories stamped to start further ahead than this '
                                'are rejected (a clock mix-up) [s]', low=0.0, high=1e6,
                                check=positive),
        'joint_state_timeout': Spec(0.1, 'joint states older than this stop the arm [s]',
                                    low=0.0, high=3600.0, check=positive),
    }


class IKControllerNode(Node):
    """Turns timed hand waypoints into joint velocity commands (see the package README)."""

    def __init__(self, **kwargs):
        super().__init__('ik_controller', **kwargs)
        robot = ros_params.robot_specs()
        ros_params.declare(self, robot)
        self.model = ros_params.load_robot_model(self)
        dof = self.model.dof
        self.specs = controller_specs(dof)
        self.add_on_set_parameters_callback(ros_params.validator(self.specs, self._check_batch))
        ros_params.declare(self, self.specs)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        rate = self.get_parameter('control_rate').value
        self.lockstep = self.get_parameter('lockstep').value
        self.controller = TrackingController(self.model, 1.0 / rate, self._read_settings())
        self._settings_dirty = False
        self._joint_index = {name: i for i, name in enumerate(self.model.joint_names)}
        self._order_cache: dict = {}
        self._q: Optional[np.ndarray] = None
        self._q_stamp: Optional[float] = None
        self._q_received = -math.inf            # monotonic time of the last good joint state
        self._last_tick_stamp: Optional[float] = None
        self._resync_reason: Optional[str] = None   # restart from the measured pose, and why
        self._last_timer: Optional[float] = None
        self.timer_ticks = 0
        self._ticks = 0
        self.missed_periods = 0
        self._joint_state_timeout = self.get_parameter('joint_state_timeout').value
        self._loader = BackgroundLoader()
        # waiting | holding | tracking | velocity_limited | out_of_reach | stale | fault
        self.state = 'waiting'
        self.last_result = None
        self.last_result_before = None
        # Tick durations since the last diagnostics: count, sum and max [s].
        self._tick_count, self._tick_sum, self._tick_max = 0, 0.0, 0.0
        self._last_log: dict = {}
        self.warnings = collections.deque(maxlen=50)   # the latest, for diagnostics and tests

        self.position_interface = self.get_parameter('command_interface').value == 'position'
        self.command_pub = self.create_publisher(
            Float64MultiArray, POSITION_COMMAND_TOPIC if self.position_interface
            else COMMAND_TOPIC, RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.reference_path_pub = self.create_publisher(Path, '~/reference_path', 1)
        self.executed_path_pub = self.create_publisher(Path, '~/executed_path', 1)
        self.markers_pub = self.create_publisher(MarkerArray, '~/waypoint_markers', latched)
        self._reference_path = collections.deque(maxlen=PATH_LENGTH)
        self._executed_path = collections.deque(maxlen=PATH_LENGTH)
        self.reference_pub = self.create_publisher(JointState, '~/joint_reference', RELIABLE)
        self.reference_pose_pub = self.create_publisher(PoseStamped, '~/reference_pose', 10)
        self.current_pose_pub = self.create_publisher(PoseStamped, '~/current_pose', 10)
        self.error_pub = self.create_publisher(Float64, '~/tracking_error', 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # Joint states come as bytes: the usual ones are read straight into an array
        # (serialized_io), anything else through rclpy's conversion.
        self._state_reader = None
        self._state_reader_key: Optional[tuple] = None   # (names, frame_id) it was built for
        self._state_order: Optional[np.ndarray] = None
        self.create_subscription(JointState, '/joint_states',
                                 self._guarded(self._on_serialized_joint_state, 'JointState'),
                                 RELIABLE, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, '~/trajectory',
                                 self._guarded(self._on_trajectory), RELIABLE)
        self.create_subscription(PoseStamped, '~/target_pose',
                                 self._guarded(self._on_target_pose), RELIABLE)
        self._command_msg = Float64MultiArray()
        self._listeners, self._listeners_checked = (0, 0, 0, 0), -math.inf
        # Commands go out as bytes written in place; None: the RMW wants rclpy's conversion.
        self._command_writer = serialized_io.float64_array_writer(dof)
        self._reference_msg = JointState(name=list(self.model.joint_names))
        self._reference_pose_msg = PoseStamped()
        self._current_pose_msg = PoseStamped()
        self._error_msg = Float64()
        self._reference_pose_msg.header.frame_id = self.model.base_frame
        self._current_pose_msg.header.frame_id = self.model.base_frame
        if self.lockstep:
            # Lock-step ticks come with joint states; this only watches for their absence.
            self.create_timer(0.02, self._watchdog,
                              clock=RosClock(clock_type=ClockType.STEADY_TIME))
        else:
            self.timer = self.create_timer(1.0 / rate, self._on_timer)
        self._housekeeping: list = []          # [due, period, publish] run by _on_timer
        if self.lockstep:
            self.create_timer(1.0, self._publish_diagnostics)
            self.create_timer(PATH_PERIOD_S, self._publish_paths)
        else:
            # On the control timer, right after a tick: the slack before the next period
            # absorbs them (diagnostics take about 0.4 ms here, cold, once a second; on a
            # timer of their own they made the control tick after them late).
            started = time.monotonic()
            self._housekeeping = [[started + 1.0, 1.0, self._publish_diagnostics],
                                  [started + PATH_PERIOD_S, PATH_PERIOD_S, self._publish_paths]]
        self.get_logger().info(
            f'controlling {self.model.robot_name}: joints {self.model.joint_names}, '
            f'{self.model.base_frame} -> {self.model.tip_frame}, {rate:g} Hz'
            + (' (lockstep)' if self.lockstep else ''))

    # -- parameters -----------------------------------------------------------------------------

    def _check_batch(self, parameters) -> Optional[str]:
        for parameter in parameters:
            if parameter.name == 'rest_pose' and parameter.type_ != Parameter.Type.NOT_SET:
                error = ros_params.finite_array(self.model.dof)(parameter.value)
                if error:
                    return f'rest_pose: {error}'
                pose = np.asarray(parameter.value, dtype=float)
                inside = self.model.limits.contains(pose, tolerance=1e-9)
                if not np.all(inside):
                    bad = [self.model.joint_names[i] for i in np.flatnonzero(~inside)]
                    return f'rest_pose: outside the joint limits of {bad}'
        return None

    def _read_settings(self) -> ControllerSettings:
        value = self.get_parameter
        rest = ros_params.value_or_none(self, 'rest_pose')
        return ControllerSettings(
            epsilon=value('epsilon').value, damping=value('damping').value,
            damping_threshold=value('damping_threshold').value,
            joint_weights=np.array(value('joint_weights').value, dtype=float),
            rest_pose=np.array(rest, dtype=float) if rest else None,
            pullback_gain=value('pullback_gain').value,
            model_correction=value('model_correction').value,
            joint_feedback_gain=value('joint_feedback_gain').value,
            track_orientation=value('track_orientation').value,
            max_linear_speed=value('max_linear_speed').value,
            max_linear_acceleration=value('max_linear_acceleration').value,
            max_angular_speed=value('max_angular_speed').value,
            settings_blend_time=value('settings_blend_time').value,
            max_hand_speed=value('max_hand_speed').value,
            correction_gain=value('correction_gain').value,
            orientation_weight=value('orientation_weight').value,
            max_hand_acceleration=value('max_hand_acceleration').value,
            max_joint_acceleration=value('max_joint_acceleration').value,
            max_hand_angular_speed=value('max_hand_angular_speed').value)

    def _on_parameters_set(self, parameters) -> None:
        # Applied at the start of the next tick, never in the middle of one.
        self._settings_dirty = True
        for parameter in parameters:
            if parameter.name == 'joint_state_timeout':
                self._joint_state_timeout = parameter.value

    def _apply_settings(self) -> None:
        if self._settings_dirty:
            self._settings_dirty = False
            self.controller.update_settings(self._read_settings())

    # -- inputs ---------------------------------------------------------------------------------

    def _guarded(self, callback, what: Optional[str] = None):
        """Wrap an input callback so that no input, however odd, can take the node down."""
        def guarded(msg):
            try:
                callback(msg)
            except Exception as exc:  # a bug, or input nobody foresaw: drop it, say so
                self._warn('internal', f'{what or type(msg).__name__} ignored: internal error '
                           f'{exc!r}')
        return guarded

    def _warn(self, key: str, text: str) -> None:
        """Log a warning at most every LOG_THROTTLE_S per kind; keep it for diagnostics."""
        self.warnings.append(text)
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= LOG_THROTTLE_S:
            self._last_log[key] = now
            self.get_logger().warning(text)

    def _on_serialized_joint_state(self, data: bytes) -> None:
        reader = self._state_reader
        read = reader.read(data) if reader is not None else None
        if read is not None:
            sec, nanosec, position, velocity_count, effort_count = read
            count = reader.count
            if (len(position) == count and velocity_count in (0, count)
                    and effort_count in (0, count)):
                self._use_joint_positions(position[self._state_order], sec + nanosec * 1e-9)
                return
        # Another form, other names, or something to complain about: the full path.
        msg = deserialize_message(data, JointState)
        key = (tuple(msg.name), msg.header.frame_id)
        if self._on_joint_state(msg) and key != self._state_reader_key:
            # Once per kind of message: where no reader fits, the full path stays in use.
            self._state_reader_key = key
            self._state_reader = serialized_io.joint_state_reader(msg, data)
            self._state_order = self._order_cache[key[0]]

    def _on_joint_state(self, msg: JointState) -> bool:
        """Take a joint state; True if it was whole and used, False if not (and said why)."""
        names = tuple(msg.name)
        order = self._order_cache.get(names)
        if order is None:
            missing = [n for n in self.model.joint_names if n not in names]
            if missing:
                self._warn('joint_state', f'joint state ignored: it lacks joints {missing}')
                return False
            if len(set(names)) != len(names):
                self._warn('joint_state', 'joint state ignored: a joint name appears twice')
                return False
            order = np.array([names.index(n) for n in self.model.joint_names])
            self._order_cache[names] = order
        if len(msg.position) != len(names):
            self._warn('joint_state', f'joint state ignored: {len(names)} names but '
                       f'{len(msg.position)} positions')
            return False
        arrays_ok = (len(msg.velocity) in (0, len(names))
                     and len(msg.effort) in (0, len(names)))
        if not arrays_ok:
            # Only positions are used; say once in a while that the rest was malformed.
            self._warn('joint_state_arrays', 'joint state velocity/effort arrays do not match '
                       'its names: ignored (positions are used)')
        used = self._use_joint_positions(np.asarray(msg.position, dtype=float)[order],
                                         time_to_seconds(msg.header.stamp))
        return used and arrays_ok

    def _use_joint_positions(self, q: np.ndarray, stamp: float) -> bool:
        """Take measured joints (model order) stamped ``stamp`` [s]; False if rejected."""
        if not np.isfinite(q).all():
            self._warn('joint_state', 'joint state ignored: non-finite positions')
            return False
        if not self.lockstep and stamp > 0.0 and self._q_stamp and stamp < self._q_stamp:
            if self._q_stamp - stamp < RESYNC_TIME_JUMP_S:
                self._warn('joint_state_order', 'joint state ignored: older than the last one')
                return False
            self._resync_reason = 'joint state time went backwards'
        if self.controller.seeded and self._resync_reason is None:
            jump = float(np.abs(q - self.controller.theta).max())
            if jump > RESYNC_JOINT_JUMP_RAD:
                self._resync_reason = f'the measured joints jumped {jump:.2f} rad'
        self._q = q
        self._q_stamp = stamp
        self._q_received = time.monotonic()
        if self.lockstep:
            self._lockstep_tick()
        return True

    def _now(self) -> float:
        if self.lockstep and self._q_stamp is not None:
            return self._q_stamp
        clock = self.get_clock()
        if clock.ros_time_is_active:        # use_sim_time: /clock
            return clock.now().nanoseconds * 1e-9
        # Otherwise the ROS clock reads the system time: the same, without building a Time.
        return time.time()

    def _on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        receipt = self._now()
        track = self.controller.settings.track_orientation
        base = self.model.base_frame
        if self.lockstep or len(msg.points) <= BACKGROUND_POINTS:
            try:
                waypoints = waypoints_from_message(msg, base)
                start = self._start_time(waypoints, receipt)
                arrays = self._arrays(waypoints, track)
                used = self.controller.set_trajectory(
                    start, arrays[0], arrays[1], arrays[2], linear_velocities=arrays[3],
                    angular_velocities=arrays[4])
            except (TrajectoryError, ValueError) as exc:
                self._warn('trajectory', f'trajectory rejected: {exc}')
                return
            self._accepted(waypoints, start, used)
            return
        max_delay = self.get_parameter('max_start_delay').value

        def convert():
            # A worker thread: nothing here touches the node, only pure code.
            waypoints = waypoints_from_message(msg, base)
            wanted = self._start_time(waypoints, receipt, max_delay)
            start = max(wanted, receipt + BACKGROUND_MARGIN_S)
            arrays = self._arrays(waypoints, track)
            prepared = self.controller.prepare_trajectory(
                start, arrays[0], arrays[1], arrays[2], linear_velocities=arrays[3],
                angular_velocities=arrays[4])
            return waypoints, wanted, start, arrays, prepared
        self._loader.submit(convert)

    def _start_time(self, waypoints, receipt: float, max_delay: Optional[float] = None) -> float:
        if waypoints.stamp == 0.0:
            return receipt
        if max_delay is None:
            max_delay = self.get_parameter('max_start_delay').value
        if waypoints.stamp - receipt > max_delay:
            raise TrajectoryError(f'its start stamp is {waypoints.stamp - receipt:.1f} s ahead '
                                  f'(max_start_delay {max_delay:g} s): a clock mix-up?')
        return waypoints.stamp

    @staticmethod
    def _arrays(waypoints, track_orientation: bool) -> tuple:
        # Position-only tracking ignores waypoint orientations (often left as identity): the
        # reference keeps the hand's present orientation, so turning track_orientation on
        # later holds it rather than swinging the hand to whatever the message carried.
        return (waypoints.times, waypoints.positions,
                waypoints.orientations if track_orientation else None,
                waypoints.linear_velocities,
                waypoints.angular_velocities if track_orientation else None)

    def _accepted(self, waypoints, wanted: float, used: float) -> None:
        for note in waypoints.notes:
            self._warn('trajectory_note', f'trajectory: {note}')
        if waypoints.stamp != 0.0 and used > wanted + BACKGROUND_MARGIN_S + 1e-9:
            self._warn('trajectory_past', f'trajectory start stamp is {used - wanted:.3f} s in '
                       'the past: starting it now')
        self.state = 'tracking'
        self._publish_waypoint_markers(waypoints)
        self.get_logger().info(f'new trajectory: {len(waypoints.times)} points over '
                               f'{waypoints.times[-1]:.2f} s',
                               throttle_duration_sec=LOG_THROTTLE_S)

    def _collect_background_trajectory(self) -> None:
        done = self._loader.poll()
        if done is None:
            return
        outcome, error = done
        if error is not None:
            self._warn('trajectory', f'trajectory rejected: {error}')
            return
        waypoints, wanted, start, arrays, prepared = outcome
        try:
            if prepared is None:   # the reference could not be sampled ahead: build here
                used = self.controller.set_trajectory(
                    start, arrays[0], arrays[1], arrays[2], linear_velocities=arrays[3],
                    angular_velocities=arrays[4])
            else:
                self.controller.install_trajectory(start, prepared)
                used = start
        except (TrajectoryError, ValueError) as exc:
            self._warn('trajectory', f'trajectory rejected: {exc}')
            return
        self._accepted(waypoints, wanted, used)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        if frame and frame != self.model.base_frame:
            self._warn('target', f"target pose rejected: frame_id '{frame}' is not base_frame "
                       f"'{self.model.base_frame}'")
            return
        position, orientation = pose_arrays(msg.pose)
        norm = float(np.linalg.norm(orientation))
        if not (np.all(np.isfinite(position)) and math.isfinite(norm)) or norm < 1e-6:
            self._warn('target', 'target pose rejected: non-finite position or zero quaternion')
            return
        if not self.controller.seeded:
            self._warn('target', 'target pose ignored: no joint state received yet')
            return
        # As for trajectories: position-only tracking keeps the hand's orientation.
        track = self.controller.settings.track_orientation
        self.controller.set_target_pose(self._now(), position,
                                        orientation / norm if track else None)
        self.state = 'tracking'

    # -- the control tick -----------------------------------------------------------------------

    def _stale(self) -> bool:
        return time.monotonic() - self._q_received > self._joint_state_timeout

    def _on_timer(self) -> None:
        # Count control periods the timer skipped (a loaded machine, a long callback).
        now = time.monotonic()
        if self._last_timer is not None:
            late = (now - self._last_timer) / self.controller.dt
            if late > 1.5:
                self.missed_periods += int(round(late)) - 1
        self._last_timer = now
        self.timer_ticks += 1
        if self._q is not None:
            if self._stale():
                self._go_stale()
            else:
                self._tick(self._now())
        for job in self._housekeeping:     # at most one per period: spread, not stacked
            due, period, publish = job
            if now >= due:
                job[0] = due + period if due + period > now else now + period
                publish()
                break

    def _watchdog(self) -> None:
        # Lock-step: a slow round trip on a loaded machine is not a lost simulator; only a
        # long silence is (and the simulator, waiting for us, has not moved meanwhile).
        silence = time.monotonic() - self._q_received
        if self._q is not None and silence > max(self._joint_state_timeout,
                                                 LOCKSTEP_SILENCE_S):
            self._go_stale()

    def _lockstep_tick(self) -> None:
        stamp = self._q_stamp
        if self._last_tick_stamp is not None and stamp == self._last_tick_stamp:
            return  # a state we have answered already (the simulator's handshake)
        if self.command_pub.get_subscription_count() == 0:
            return  # nobody would hear the answer yet; the simulator will offer it again
        if self._last_tick_stamp is not None and stamp < self._last_tick_stamp:
            self._resync_reason = 'simulation time went backwards'
        self._last_tick_stamp = stamp
        self._tick(stamp)

    def _go_stale(self) -> None:
        if self.state != 'stale':
            self._warn('stale', f'no joint state for {self._joint_state_timeout:g} s: '
                       'commanding zero velocity')
        self.state = 'stale'
        self.publish_zero()

    def _tick(self, now: float) -> None:
        started = time.perf_counter()
        try:
            self._tick_unguarded(now)
        except Exception as exc:  # never let a bug leave the last command standing
            self.publish_zero()
            self.state = 'fault'
            self._resync_reason = f'an internal error ({exc!r})'
            self.get_logger().error(f'control tick failed, commanding zero: {exc!r}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
        duration = time.perf_counter() - started
        self._tick_count += 1
        self._tick_sum += duration
        if duration > self._tick_max:
            self._tick_max = duration

    def _tick_unguarded(self, now: float) -> None:
        if self.state == 'fault' or (self.state == 'stale' and not self.lockstep):
            # The arm may have moved meanwhile (in lock-step it cannot have).
            self._resync_reason = self._resync_reason or 'joint states are back'
        if self._resync_reason is not None and self.controller.seeded:
            # Restart from where the arm is, holding still: no jump.
            self.get_logger().info(f'{self._resync_reason}: holding at the measured pose',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            self.controller.seed(self._q, now)
            self.state = 'holding'
        self._resync_reason = None
        self._apply_settings()
        self._collect_background_trajectory()
        first = not self.controller.seeded
        result = self.controller.tick(now, self._q)
        if first:
            self.state = 'holding'
            if ros_params.value_or_none(self, 'rest_pose') is None:
                # Make the rest pose in use visible (and settable) as the parameter.
                self.set_parameters([Parameter('rest_pose', Parameter.Type.DOUBLE_ARRAY,
                                               [float(v) for v in self.controller.theta])])
                self._settings_dirty = False
        self.state = self._state_after(result, now)
        self.last_result_before, self.last_result = self.last_result, result
        self._publish_command(result.theta if self.position_interface else result.command)
        self._ticks += 1
        previous = self.last_result_before
        if self._ticks % PATH_EVERY == 0 and previous is not None:
            # Pairs at one instant: r_n (the last tick's target) and the hand f(q_n).
            self._reference_path.append(self._path_pose(now, previous.reference.position,
                                                        previous.reference.orientation))
            hand = result.measured_pose
            self._executed_path.append(self._path_pose(
                now, hand.translation, quaternion_from_rotation(hand.rotation)))
        self._publish_reference(now, result)

    def _state_after(self, result, now: float) -> str:
        if result.reference_residual > REACH_TOLERANCE_M:
            if result.step_shortfall < 0.5:
                return 'velocity_limited'   # it could go there, only not at once
            if self.state != 'out_of_reach':
                self._warn('reach', 'the reference is out of reach: the hand goes as close as '
                           f'it can ({1e3 * result.reference_residual:.1f} mm short)')
            return 'out_of_reach'
        return 'tracking' if self.controller.reference_moving(now) else 'holding'

    def _publish_reference(self, now: float, result) -> None:
        # These topics are built and published only while someone listens (building and
        # publishing one costs 15–20 µs, a good part of a 1 kHz tick).
        listening = self._listening()
        if any(listening):
            # θ_{n+1} and r_{n+1} are targets for the end of this period: stamp them so.
            stamp = seconds_to_time(now)
            target_stamp = seconds_to_time(now + self.controller.dt)
        if listening[0]:
            reference = self._reference_msg
            reference.header.stamp = target_stamp
            reference.position = result.theta.tolist()
            reference.velocity = result.omega.tolist()
            self.reference_pub.publish(reference)
        if listening[1]:
            self._reference_pose_msg.header.stamp = target_stamp
            fill_pose(self._reference_pose_msg.pose, result.reference.position,
                      result.reference.orientation)
            self.reference_pose_pub.publish(self._reference_pose_msg)
        if listening[2]:
            self._current_pose_msg.header.stamp = stamp
            fill_pose(self._current_pose_msg.pose, result.measured_pose.translation,
                      quaternion_from_rotation(result.measured_pose.rotation))
            self.current_pose_pub.publish(self._current_pose_msg)
        if listening[3]:
            self._error_msg.data = result.tracking_error
            self.error_pub.publish(self._error_msg)

    def _listening(self) -> tuple:
        """Subscriber counts of joint_reference, reference_pose, current_pose, tracking_error."""
        now = time.monotonic()
        # On the timer, looked up every LISTENERS_CHECK_S (four lookups cost about 10 µs a
        # tick): a new listener hears within that. In lock-step every tick: arm_sim's
        # pliant mode waits for the joint reference of each step.
        if self.lockstep or now >= self._listeners_checked + LISTENERS_CHECK_S:
            self._listeners_checked = now
            self._listeners = tuple(publisher.get_subscription_count() for publisher in (
                self.reference_pub, self.reference_pose_pub, self.current_pose_pub,
                self.error_pub))
        return self._listeners

    def publish_zero(self) -> None:
        """Command the arm to stop: zero velocity (or, on a position interface, to hold)."""
        if self.position_interface:
            hold = self.controller.theta if self.controller.seeded else self._q
            if hold is None:
                return   # nothing known to hold yet
            self._publish_command(self.model.limits.clip(hold))
        else:
            self._publish_command(np.zeros(self.model.dof))

    def _publish_command(self, values: np.ndarray) -> None:
        if self._command_writer is not None:
            self.command_pub.publish(self._command_writer.serialize(values))
        else:
            self._command_msg.data = values.tolist()
            self.command_pub.publish(self._command_msg)

    def shutdown(self) -> None:
        """Send the final stop command and give DDS a moment to deliver it."""
        self.publish_zero()
        self.command_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.5))

    # -- RViz ------------------------------------------------------------------------------------

    def _path_pose(self, now: float, position, orientation) -> PoseStamped:
        pose = PoseStamped()
        pose.header.frame_id = self.model.base_frame
        pose.header.stamp = seconds_to_time(max(now, 0.0))
        fill_pose(pose.pose, position, orientation)
        return pose

    def _publish_paths(self) -> None:
        for publisher, poses in ((self.reference_path_pub, self._reference_path),
                                 (self.executed_path_pub, self._executed_path)):
            if poses and publisher.get_subscription_count():
                path = Path(poses=list(poses))
                path.header = poses[-1].header
                publisher.publish(path)

    def _publish_waypoint_markers(self, waypoints) -> None:
        picked = np.unique(np.linspace(0, len(waypoints.times) - 1,
                                       min(len(waypoints.times), MARKER_POINTS)).astype(int))
        points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                  for p in waypoints.positions[picked]]
        stamp = self.get_clock().now().to_msg()
        spheres = Marker(type=Marker.SPHERE_LIST, action=Marker.ADD, ns='waypoints', id=0,
                         points=points)
        spheres.scale.x = spheres.scale.y = spheres.scale.z = 0.01
        spheres.color.r, spheres.color.g, spheres.color.b, spheres.color.a = 1.0, 0.5, 0.0, 1.0
        line = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns='waypoints', id=1,
                      points=points)
        line.scale.x = 0.002
        line.color.r, line.color.g, line.color.b, line.color.a = 0.6, 0.6, 0.6, 0.8
        for marker in (spheres, line):
            marker.header.frame_id = self.model.base_frame
            marker.header.stamp = stamp
            marker.pose.orientation.w = 1.0
        self.markers_pub.publish(MarkerArray(markers=[
            Marker(action=Marker.DELETEALL, ns='waypoints'), spheres, line]))

    # -- diagnostics ----------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name='ik_controller: tracking',
                                  hardware_id=self.model.robot_name)
        result = self.last_result
        count, total, longest = self._tick_count, self._tick_sum, self._tick_max
        self._tick_count, self._tick_sum, self._tick_max = 0, 0.0, 0.0
        level, message = {
            'waiting': (DiagnosticStatus.WARN, 'waiting for /joint_states'),
            'stale': (DiagnosticStatus.ERROR, f'no joint state for more than '
                      f'{self._joint_state_timeout:g} s: commanding zero velocity'),
            'fault': (DiagnosticStatus.ERROR, 'internal error: commanding zero velocity'),
            'out_of_reach': (DiagnosticStatus.WARN, 'reference out of reach: the hand goes as '
                             'close as it can'),
            'velocity_limited': (DiagnosticStatus.WARN, 'velocity-limited: catching up with '
                                 'the reference'),
        }.get(self.state, (DiagnosticStatus.OK, self.state))
        if result is not None and result.locked_joints and level == DiagnosticStatus.OK:
            level = DiagnosticStatus.WARN
            message = f'{self.state}: joints at a position limit'
        status.level, status.message = level, message
        values = {'state': self.state,
                  'last_warning': self.warnings[-1] if self.warnings else '',
                  'tick_time_mean_ms': f'{1e3 * total / max(count, 1):.4f}',
                  'tick_time_max_ms': f'{1e3 * longest:.4f}',
                  'timer_ticks': str(self.timer_ticks),
                  'missed_periods': str(self.missed_periods)}
        if result is not None:
            values.update({
                'smallest_singular_value': f'{result.smallest_singular_value:.6g}',
                'manipulability': f'{result.manipulability:.6g}',
                'damping_in_use': f'{result.damping:.6g}',
                'tracking_error_m': f'{result.tracking_error:.6g}',
                'velocity_scale': f'{result.velocity_scale:.4f}',
                'reference_residual_m': f'{result.reference_residual:.6g}'})
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik ik_controller``."""
    sys.exit(run_node(IKControllerNode, args))


if __name__ == '__main__':
    main()
