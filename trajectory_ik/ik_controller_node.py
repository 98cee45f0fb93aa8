"""The ``ik_controller`` node: hand waypoints in, joint velocity commands out (DESIGN.md §3).

Thin ROS glue around :class:`tracking_controller.TrackingController`: parameters, topics, timing.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import PoseStamped
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from . import ros_params
from .node_main import run_node
from .ros_conversions import duration_to_seconds
from .ros_conversions import fill_pose
from .ros_conversions import pose_arrays
from .ros_conversions import seconds_to_time
from .ros_conversions import time_to_seconds
from .ros_conversions import vector_array
from .ros_params import Spec
from .tracking_controller import ControllerSettings
from .tracking_controller import quaternion_from_rotation
from .tracking_controller import TrackingController
from .trajectory import TrajectoryError

COMMAND_TOPIC = '/forward_velocity_controller/commands'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LOG_THROTTLE_S = 2.0


def controller_specs(dof: int) -> dict:
    """The run-time parameters of the controller (after the robot is known)."""
    positive = ros_params.finite_at_least(0.0, strict=True)
    non_negative = ros_params.finite_at_least(0.0)
    return {
        'control_rate': Spec(1000.0, 'control ticks per second [Hz]', read_only=True,
                             low=1.0, high=10000.0, check=positive),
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
        'settings_blend_time': Spec(0.25, 'changes of the settings above are cross-faded in '
                                    'over this time, so commands never jump [s]; 0: at once',
                                    low=0.0, high=60.0, check=non_negative),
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
        self.state = 'waiting'                  # waiting | tracking | holding | stale
        self.last_result = None
        self._tick_times: list = []
        self._last_log: dict = {}

        self.command_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, RELIABLE)
        self.reference_pub = self.create_publisher(JointState, '~/joint_reference', RELIABLE)
        self.reference_pose_pub = self.create_publisher(PoseStamped, '~/reference_pose', 10)
        self.current_pose_pub = self.create_publisher(PoseStamped, '~/current_pose', 10)
        self.error_pub = self.create_publisher(Float64, '~/tracking_error', 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, '/joint_states', self._on_joint_state, RELIABLE)
        self.create_subscription(MultiDOFJointTrajectory, '~/trajectory', self._on_trajectory,
                                 RELIABLE)
        self.create_subscription(PoseStamped, '~/target_pose', self._on_target_pose, RELIABLE)
        self._command_msg = Float64MultiArray()
        self._reference_msg = JointState(name=list(self.model.joint_names))
        self._reference_pose_msg = PoseStamped()
        self._current_pose_msg = PoseStamped()
        self._reference_pose_msg.header.frame_id = self.model.base_frame
        self._current_pose_msg.header.frame_id = self.model.base_frame
        if not self.lockstep:
            self.timer = self.create_timer(1.0 / rate, self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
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
            settings_blend_time=value('settings_blend_time').value)

    def _on_parameters_set(self, parameters) -> None:
        # Applied at the start of the next tick, never in the middle of one.
        self._settings_dirty = True

    def _apply_settings(self) -> None:
        if self._settings_dirty:
            self._settings_dirty = False
            self.controller.update_settings(self._read_settings())

    # -- inputs ---------------------------------------------------------------------------------

    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= LOG_THROTTLE_S:
            self._last_log[key] = now
            self.get_logger().warning(text)

    def _on_joint_state(self, msg: JointState) -> None:
        names = tuple(msg.name)
        order = self._order_cache.get(names)
        if order is None:
            missing = [n for n in self.model.joint_names if n not in names]
            if missing:
                self._warn('joint_state', f'joint state ignored: it lacks joints {missing}')
                return
            order = np.array([names.index(n) for n in self.model.joint_names])
            self._order_cache[names] = order
        if len(msg.position) != len(names):
            self._warn('joint_state', f'joint state ignored: {len(names)} names but '
                       f'{len(msg.position)} positions')
            return
        q = np.asarray(msg.position, dtype=float)[order]
        if not np.all(np.isfinite(q)):
            self._warn('joint_state', 'joint state ignored: non-finite positions')
            return
        self._q = q
        self._q_stamp = time_to_seconds(msg.header.stamp)
        self._q_received = time.monotonic()
        if self.lockstep:
            self._lockstep_tick()

    def _now(self) -> float:
        if self.lockstep and self._q_stamp is not None:
            return self._q_stamp
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        frame = msg.header.frame_id
        if frame and frame != self.model.base_frame:
            self._warn('trajectory', f"trajectory rejected: frame_id '{frame}' is not "
                       f"base_frame '{self.model.base_frame}'")
            return
        if not msg.points:
            self._warn('trajectory', 'trajectory rejected: it has no points')
            return
        times, positions, orientations, linear, angular = [], [], [], [], []
        for i, point in enumerate(msg.points):
            if not point.transforms:
                self._warn('trajectory', f'trajectory rejected: point {i} has no transform')
                return
            position, orientation = pose_arrays(point.transforms[0])
            times.append(duration_to_seconds(point.time_from_start))
            positions.append(position)
            orientations.append(orientation)
            if point.velocities:
                linear.append(vector_array(point.velocities[0].linear))
                angular.append(vector_array(point.velocities[0].angular))
        given = len(linear) == len(msg.points)
        stamp = time_to_seconds(msg.header.stamp)
        now = self._now()
        start = now if stamp == 0.0 else stamp
        # Position-only tracking ignores waypoint orientations (often left as identity): the
        # reference keeps the hand's present orientation, so turning track_orientation on
        # later holds it rather than swinging the hand to whatever the message carried.
        keep_orientation = not self.controller.settings.track_orientation
        try:
            used = self.controller.set_trajectory(
                start, np.array(times), np.array(positions),
                None if keep_orientation else np.array(orientations),
                linear_velocities=np.array(linear) if given else None,
                angular_velocities=np.array(angular) if given else None)
        except (TrajectoryError, ValueError) as exc:
            self._warn('trajectory', f'trajectory rejected: {exc}')
            return
        if stamp != 0.0 and used > stamp + 1e-9:
            self._warn('trajectory_past', f'trajectory start stamp is {used - stamp:.3f} s in '
                       'the past: starting it now')
        self.state = 'tracking'
        self.get_logger().info(f'new trajectory: {len(msg.points)} points over '
                               f'{times[-1]:.2f} s')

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

    def _on_timer(self) -> None:
        if self._q is None:
            return
        if time.monotonic() - self._q_received > self.get_parameter('joint_state_timeout').value:
            self._go_stale()
            return
        self._tick(self._now())

    def _lockstep_tick(self) -> None:
        stamp = self._q_stamp
        if self._last_tick_stamp is not None and stamp == self._last_tick_stamp:
            return  # a state we have answered already (the simulator's handshake)
        if self.command_pub.get_subscription_count() == 0:
            return  # nobody would hear the answer yet; the simulator will offer it again
        if self._last_tick_stamp is not None and stamp < self._last_tick_stamp:
            # Simulation time went back (a reset): start again from the measured pose.
            self.get_logger().info('simulation time went backwards: holding at the new pose')
            self.controller.seed(self._q, stamp)
            self.state = 'holding'
        self._last_tick_stamp = stamp
        self._tick(stamp)

    def _go_stale(self) -> None:
        if self.state != 'stale':
            self._warn('stale', 'joint states are stale: commanding zero velocity')
            self._state_before_stale = self.state
        self.state = 'stale'
        self.publish_zero()

    def _tick(self, now: float) -> None:
        started = time.perf_counter()
        if self.state == 'stale':
            # States are back: restart from where the arm is, holding still (no jump).
            self.get_logger().info('joint states are back: resuming from the measured pose')
            self.controller.seed(self._q, now)
            self.state = 'holding'
        self._apply_settings()
        first = not self.controller.seeded
        result = self.controller.tick(now, self._q)
        if first:
            self.state = 'holding'
            if ros_params.value_or_none(self, 'rest_pose') is None:
                # Make the rest pose in use visible (and settable) as the parameter.
                self.set_parameters([Parameter('rest_pose', Parameter.Type.DOUBLE_ARRAY,
                                               [float(v) for v in self.controller.theta])])
                self._settings_dirty = False
        self.last_result = result
        self._command_msg.data = result.command.tolist()
        self.command_pub.publish(self._command_msg)
        self._publish_reference(now, result)
        self._tick_times.append(time.perf_counter() - started)

    def _publish_reference(self, now: float, result) -> None:
        # θ_{n+1} and r_{n+1} are targets for the end of this period: stamp them so.
        stamp = seconds_to_time(now)
        target_stamp = seconds_to_time(now + self.controller.dt)
        reference = self._reference_msg
        reference.header.stamp = target_stamp
        reference.position = result.theta.tolist()
        reference.velocity = result.omega.tolist()
        self.reference_pub.publish(reference)
        self._reference_pose_msg.header.stamp = target_stamp
        fill_pose(self._reference_pose_msg.pose, result.reference.position,
                  result.reference.orientation)
        self.reference_pose_pub.publish(self._reference_pose_msg)
        self._current_pose_msg.header.stamp = stamp
        fill_pose(self._current_pose_msg.pose, result.measured_pose.translation,
                  quaternion_from_rotation(result.measured_pose.rotation))
        self.current_pose_pub.publish(self._current_pose_msg)
        self.error_pub.publish(Float64(data=result.tracking_error))

    def publish_zero(self) -> None:
        """Command zero velocity on every joint."""
        self._command_msg.data = [0.0] * self.model.dof
        self.command_pub.publish(self._command_msg)

    def shutdown(self) -> None:
        """Send the final zero command and give DDS a moment to deliver it."""
        self.publish_zero()
        self.command_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.5))

    # -- diagnostics ----------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name='ik_controller: tracking',
                                  hardware_id=self.model.robot_name)
        result = self.last_result
        ticks = np.array(self._tick_times) if self._tick_times else np.zeros(1)
        self._tick_times = []
        level, message = {
            'waiting': (DiagnosticStatus.WARN, 'waiting for /joint_states'),
            'stale': (DiagnosticStatus.ERROR, 'joint states are stale: commanding zero'),
        }.get(self.state, (DiagnosticStatus.OK, self.state))
        if result is not None and self.state not in ('stale', 'waiting'):
            if result.velocity_scale < 1.0:
                level, message = DiagnosticStatus.WARN, f'{self.state}: velocity-limited'
            if result.locked_joints:
                level = DiagnosticStatus.WARN
                message = f'{self.state}: joints at a position limit'
        status.level, status.message = level, message
        values = {'state': self.state, 'tick_time_mean_ms': f'{1e3 * ticks.mean():.4f}',
                  'tick_time_max_ms': f'{1e3 * ticks.max():.4f}'}
        if result is not None:
            values.update({
                'smallest_singular_value': f'{result.smallest_singular_value:.6g}',
                'manipulability': f'{result.manipulability:.6g}',
                'damping_in_use': f'{result.damping:.6g}',
                'tracking_error_m': f'{result.tracking_error:.6g}',
                'velocity_scale': f'{result.velocity_scale:.4f}'})
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik ik_controller``."""
    sys.exit(run_node(IKControllerNode, args))


if __name__ == '__main__':
    main()
