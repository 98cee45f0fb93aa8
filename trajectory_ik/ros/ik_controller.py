"""The ``ik_controller`` node: hand waypoints in, joint velocity commands out.

Wiring and the tick around :class:`~trajectory_ik.core.tracking_controller.TrackingController`:
joint states are decoded by :mod:`.joint_state_decoding` and kept by :mod:`.measured_joints`,
trajectories come in through :mod:`.trajectory_intake`, what goes out is built by
:mod:`.controller_messages` and :mod:`.trajectory_status`; parameters are declared from
:mod:`~trajectory_ik.core.controller_settings` and :mod:`.controller_options`. See
docs/architecture.md for one tick's data flow, docs/topics.md for the topics.

Why this module is longer than the others: it is the wiring of six inputs, eleven outputs,
two clocks (a timer, or lock-step) and the controller's states; each handler is a few lines
that hand the message to one of the classes above.
"""
from __future__ import annotations

import sys
import time
from typing import Optional

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
import numpy as np
import rclpy
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.collision_avoidance import CollisionAvoidance
from trajectory_ik.core.collision_settings import CollisionSettings
from trajectory_ik.core.controller_settings import ControllerSettings
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import from_values
from trajectory_ik.core.declarations import merged
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.core.obstacles import ObstacleSet
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros import names
from trajectory_ik.ros.control_timer import ControlTimer
from trajectory_ik.ros.control_timer import PeriodicJob
from trajectory_ik.ros.controller_messages import controller_diagnostics
from trajectory_ik.ros.controller_messages import PATH_EVERY
from trajectory_ik.ros.controller_messages import TickTimes
from trajectory_ik.ros.controller_options import ControllerNodeOptions
from trajectory_ik.ros.controller_outputs import ControllerOutputs
from trajectory_ik.ros.controller_state import ControllerState
from trajectory_ik.ros.controller_state import state_after_tick
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.ros.measured_joints import MeasuredJoints
from trajectory_ik.ros.obstacle_messages import apply_marker_array
from trajectory_ik.ros.obstacle_messages import avoidance_diagnostics
from trajectory_ik.ros.obstacle_messages import declare_obstacle_parameters
from trajectory_ik.ros.parameters import ParameterTable
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import RESOLVED_ROBOT_PARAMETERS
from trajectory_ik.ros.robot_description import resolved_robot_values
from trajectory_ik.ros.robot_description import RobotDescription
from trajectory_ik.ros.robot_description import urdf_directory
from trajectory_ik.ros.robot_description import within_joint_limits
from trajectory_ik.ros.streamed_targets import target_pose
from trajectory_ik.ros.streamed_targets import target_twist
from trajectory_ik.ros.streamed_targets import TargetError
from trajectory_ik.ros.throttled_log import LOG_THROTTLE_S
from trajectory_ik.ros.throttled_log import ThrottledWarnings
from trajectory_ik.ros.trajectory_intake import IntakeOutcome
from trajectory_ik.ros.trajectory_intake import TrajectoryIntake
from trajectory_ik.ros.trajectory_status import TrajectoryProgress

#: Lock-step: joint states missing this long (wall time) mean the simulator is gone [s].
LOCKSTEP_SILENCE_S = 1.0
PATH_PERIOD_S = 0.5
DIAGNOSTICS_PERIOD_S = 1.0


class IKControllerNode(Node):
    """Turns timed hand waypoints into joint velocity commands (see docs/topics.md).

    Attributes:
        model: the :class:`~trajectory_ik.core.robot_model.RobotModel` controlled.
        controller: the :class:`TrackingController`.
        state: a :class:`ControllerState`.
        timer: the control timer (None in lock-step); periods: its bookkeeping.
        last_result: the last tick's :class:`~trajectory_ik.core.tick_result.TickResult`.
    """

    def __init__(self, **kwargs):
        super().__init__('ik_controller', **kwargs)
        robot = ParameterTable(self, declarations(RobotDescription),
                               resolved_later=RESOLVED_ROBOT_PARAMETERS)
        robot_values = robot.declare()
        self.model = load_robot_model(self, robot_values)
        robot.resolve(resolved_robot_values(self.model))
        self.parameters = ParameterTable(
            self, merged(declarations(ControllerNodeOptions), declarations(ControllerSettings),
                         declarations(CollisionSettings)),
            self.model.dof, checks={'rest_pose': within_joint_limits(self.model)})
        values = self.parameters.declare()
        self.add_post_set_parameters_callback(lambda _: setattr(self, '_settings_due', True))
        self.options = from_values(ControllerNodeOptions, values)
        self.lockstep = self.options.lockstep
        # Collision avoidance: the obstacles of the parameter file stay; the topic's are kept
        # apart (a DELETEALL there clears only them).
        self.fixed_obstacles = declare_obstacle_parameters(self, base_frame=self.model.base_frame)
        self.topic_obstacles = ObstacleSet()
        self.collision = CollisionAvoidance(self.model, self._collision_settings(values),
                                            self.fixed_obstacles,
                                            urdf_directory=urdf_directory(robot_values))
        self.parameters.check_batch_with(self._collision_error)
        self.controller = TrackingController(self.model, 1.0 / self.options.control_rate,
                                             self._settings(), collision_avoidance=self.collision)
        self._settings_due = False
        self.measured = MeasuredJoints(self.options.joint_state_timeout, self.lockstep)
        # Joints upstream on the chain that others move (a torso lift): measured, followed.
        self.decoder = JointStateDecoder(self.model.joint_names,
                                         self.model.uncontrolled_joint_names)
        self.intake = TrajectoryIntake(self.controller)
        self.progress = TrajectoryProgress()
        self._pending_sequence = 0
        self.warnings = ThrottledWarnings(self.get_logger())
        self.state = ControllerState.WAITING
        self.last_result = None
        self._ticks = 0
        self._last_tick_stamp: Optional[float] = None
        self.tick_times = TickTimes()
        self._create_topics()
        if self.lockstep:   # ticks come with joint states; timers only watch and report
            steady = RosClock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(0.02, self._watch_lockstep, clock=steady)
            self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=steady)
            self.create_timer(PATH_PERIOD_S, lambda: self.outputs.publish_paths(), clock=steady)
        now = time.monotonic()
        self.periods = ControlTimer(self.controller.dt, [] if self.lockstep else [
            PeriodicJob(DIAGNOSTICS_PERIOD_S, now + 1.0, self._publish_diagnostics),
            PeriodicJob(PATH_PERIOD_S, now + PATH_PERIOD_S, self.outputs.publish_paths)])
        self.timer = None if self.lockstep else self.create_timer(self.controller.dt,
                                                                  self._on_timer)
        self.get_logger().info(
            f'controlling {self.model.robot_name}: joints {self.model.joint_names}, '
            f'{self.model.base_frame} -> {self.model.tip_frame}, '
            f'{self.options.control_rate:g} Hz' + (' (lockstep)' if self.lockstep else ''))

    def _create_topics(self) -> None:
        self.outputs = ControllerOutputs(
            self, self.model, position_interface=self.options.command_interface == 'position',
            every_tick=self.lockstep)
        self.create_subscription(JointState, names.JOINT_STATES_TOPIC,
                                 self._guarded(self._on_joint_state, 'joint state'),
                                 names.RELIABLE, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, '~/trajectory',
                                 self._guarded(self._on_trajectory, 'trajectory'), names.RELIABLE)
        self.create_subscription(PoseStamped, '~/target_pose',
                                 self._guarded(self._on_target_pose, 'target pose'),
                                 names.RELIABLE)
        self.create_subscription(TwistStamped, '~/target_twist',
                                 self._guarded(self._on_target_twist, 'target twist'),
                                 names.RELIABLE)
        self.create_subscription(MarkerArray, '~/obstacles',
                                 self._guarded(self._on_obstacles, 'obstacles'), names.RELIABLE)

    # -- parameters -----------------------------------------------------------------------------

    def _settings(self) -> ControllerSettings:
        values = dict(self.parameters.values)
        for name in ('joint_weights', 'rest_pose'):
            if values[name] is not None:
                values[name] = np.array(values[name], dtype=float)
        return from_values(ControllerSettings, values)

    def _collision_settings(self, values: dict) -> CollisionSettings:
        return from_values(CollisionSettings, values)

    def _collision_error(self, values: dict) -> Optional[str]:
        """Why the collision settings of ``values`` cannot be used together, or None."""
        try:
            settings = self._collision_settings(values)
            self.collision.self_pairs.pairs(settings.safety_distance, settings.disabled,
                                            settings.enabled)
        except ParameterError as exc:
            return str(exc)
        return None

    def _apply_settings(self) -> None:
        if self._settings_due:   # between ticks, never in the middle of one
            self._settings_due = False
            self.measured.timeout = self.parameters.values['joint_state_timeout']
            self.controller.update_settings(self._settings())
            self.collision.update_settings(self._collision_settings(self.parameters.values))

    # -- inputs ---------------------------------------------------------------------------------

    def _guarded(self, callback, what: str):
        """Wrap an input callback so that no input, however odd, can take the node down."""
        def guarded(msg):
            try:
                callback(msg)
            except Exception as exc:  # a bug, or input nobody foresaw: drop it, say so
                self.warnings.warn('internal', f'{what} ignored: internal error {exc!r}')
        return guarded

    def _on_joint_state(self, data: bytes) -> None:
        try:
            reading = self.decoder.decode_bytes(data)
        except JointStateError as exc:
            self.warnings.warn('joint_state', str(exc))
            return
        if reading.note:
            self.warnings.warn('joint_state_arrays', reading.note)
        error = self.measured.take(reading.positions, reading.stamp, self.controller.theta)
        if error:
            self.warnings.warn('joint_state_order', error)
            return
        if reading.optional:   # finite ones only: a NaN torso must not poison the model
            self.model.set_uncontrolled_positions(
                {name: value for name, value in reading.optional.items() if np.isfinite(value)})
        if self.lockstep:
            self._lockstep_tick()

    def _now(self) -> float:
        if self.lockstep and self.measured.stamp is not None:
            return self.measured.stamp
        clock = self.get_clock()
        if clock.ros_time_is_active:        # use_sim_time: /clock
            return clock.now().nanoseconds * 1e-9
        return time.time()   # what the ROS clock reads then, without building a Time

    def _usable_now(self) -> Optional[str]:
        """Why a new reference cannot be taken now (no joint state, stale ones), or None."""
        if not self.controller.seeded:
            return 'no joint state received yet'
        if self.state in (ControllerState.STALE, ControllerState.FAULT):
            return f'joint states are stale (none for {self.measured.silence():.2f} s)'
        return None

    def _on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        sequence = self.progress.count()
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        problem = self._usable_now()
        if problem:
            self._decided(sequence, IntakeOutcome(stamp, error=problem))
            return
        outcome = self.intake.receive(
            msg, self._now(), max_start_delay=self.parameters.values['max_start_delay'],
            q=self.measured.q, immediate=self.lockstep)
        if outcome is None:
            self._pending_sequence = sequence   # converted in the background
        else:
            self._decided(sequence, outcome)

    def _decided(self, sequence: int, outcome) -> None:
        if outcome.error:
            self.warnings.warn('trajectory', f'trajectory rejected: {outcome.error}')
            self._publish_statuses(self.progress.rejected(outcome.stamp, sequence, outcome.error))
            return
        received = outcome.trajectory
        for note in received.notes:
            self.warnings.warn('trajectory_note', f'trajectory: {note}')
        if outcome.late > 1e-9:
            self.warnings.warn('trajectory_past', f'trajectory start stamp is '
                               f'{outcome.late:.3f} s in the past: starting it now')
        self.state = ControllerState.TRACKING
        self._publish_statuses(self.progress.accepted(outcome.stamp, sequence,
                                                      len(received.waypoints.times),
                                                      outcome.start))
        self.outputs.waypoints(received.waypoints.positions, self.get_clock().now().to_msg())
        self.get_logger().info(f'new trajectory: {len(received.waypoints.times)} points over '
                               f'{received.waypoints.times[-1]:.2f} s',
                               throttle_duration_sec=LOG_THROTTLE_S)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        try:
            position, orientation = target_pose(msg, self.model)
            self._refuse_if_unusable('target pose')
        except TargetError as exc:
            self.warnings.warn('target', str(exc))
            return
        # As for trajectories: position-only tracking keeps the hand's orientation.
        track = self.controller.settings.track_orientation
        self.controller.set_target_pose(self._now(), position, orientation if track else None)
        self._streamed('a streamed target pose')

    def _on_target_twist(self, msg: TwistStamped) -> None:
        try:
            linear, angular, in_tip_frame = target_twist(msg, self.model)
            self._refuse_if_unusable('target twist')
        except TargetError as exc:
            self.warnings.warn('twist', str(exc))
            return
        if not self.controller.settings.track_orientation:
            angular = np.zeros(3)   # position-only: the hand keeps its orientation
        self.controller.set_target_twist(self._now(), linear, angular,
                                         in_tip_frame=in_tip_frame)
        self._streamed('jogging')

    def _on_obstacles(self, msg: MarkerArray) -> None:
        for reason in apply_marker_array(self.topic_obstacles, msg,
                                         base_frame=self.model.base_frame,
                                         frames=self.collision.collision.link_names):
            self.warnings.warn('obstacles', f'obstacle rejected: {reason}')
        # Taken at the next tick (the avoidance swaps the new set in between ticks).
        self.collision.set_obstacles(list(self.fixed_obstacles) + list(self.topic_obstacles))

    def _refuse_if_unusable(self, what: str) -> None:
        problem = self._usable_now()
        if problem:
            raise TargetError(f'{what} ignored: {problem}')

    def _streamed(self, by: str) -> None:
        self._publish_statuses(self.progress.aborted(f'replaced by {by}'))
        self.state = ControllerState.TRACKING

    # -- the control tick -----------------------------------------------------------------------

    def _on_timer(self) -> None:
        now = time.monotonic()
        self.periods.count(self._now())   # in the clock the timer runs on (/clock, or wall)
        if self.measured.q is not None:
            if self.measured.stale(now):
                self._go_stale()
            else:
                self._tick(self._now())
        self.periods.run_due_job(now)

    def _watch_lockstep(self) -> None:
        # A slow round trip on a loaded machine is not a lost simulator; only a long silence
        # is (and the simulator, waiting for us, has not moved meanwhile).
        if self.measured.q is not None and self.measured.silence() > max(
                self.measured.timeout, LOCKSTEP_SILENCE_S):
            self._go_stale()

    def _lockstep_tick(self) -> None:
        stamp = self.measured.stamp
        if self._last_tick_stamp is not None and stamp == self._last_tick_stamp:
            return  # a state answered already (the simulator's handshake)
        if self.outputs.command_pub.get_subscription_count() == 0:
            return  # nobody would hear the answer yet; the simulator will offer it again
        if self._last_tick_stamp is not None and stamp < self._last_tick_stamp:
            self.measured.resync_reason = 'simulation time went backwards'
        self._last_tick_stamp = stamp
        self._tick(stamp)

    def _go_stale(self) -> None:
        if self.state != ControllerState.STALE:
            self.warnings.warn('stale', f'no joint state for {self.measured.timeout:g} s: '
                               'commanding zero velocity')
            self._publish_statuses(self.progress.aborted(
                f'joint states went stale (none for {self.measured.timeout:g} s)'))
        self.state = ControllerState.STALE
        self.publish_zero()

    def _tick(self, now: float) -> None:
        started = time.perf_counter()
        try:
            self._tick_unguarded(now)
        except Exception as exc:  # never let a bug leave the last command standing
            self.publish_zero()
            self.state = ControllerState.FAULT
            self.measured.resync_reason = f'an internal error ({exc!r})'
            self._publish_statuses(self.progress.aborted(f'internal error {exc!r}'))
            self.get_logger().error(f'control tick failed, commanding zero: {exc!r}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
        self.tick_times.add(time.perf_counter() - started)

    def _tick_unguarded(self, now: float) -> None:
        controller, measured = self.controller, self.measured
        if self.state == ControllerState.FAULT or (self.state == ControllerState.STALE
                                                   and not self.lockstep):
            # The arm may have moved meanwhile (in lock-step it cannot have).
            measured.resync_reason = measured.resync_reason or 'joint states are back'
        if measured.resync_reason is not None and controller.seeded:
            self.get_logger().info(f'{measured.resync_reason}: holding at the measured pose',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            self._publish_statuses(self.progress.aborted(measured.resync_reason))
            controller.seed(measured.q, now)
            self.state = ControllerState.HOLDING
        measured.resync_reason = None
        self._apply_settings()
        outcome = self.intake.collect()
        if outcome is not None:
            self._decided(self._pending_sequence, outcome)
        first = not controller.seeded
        result = controller.tick(now, measured.q)
        if first:
            self._resolve_rest_pose()
        self.state = self._state_after(result, now)
        previous, self.last_result = self.last_result, result
        self.outputs.command(result.theta if self.outputs.position_interface
                             else result.command)
        self._ticks += 1
        if self.progress.active is not None:
            self._publish_statuses(self.progress.observe(
                result.tracking_error, now, not controller.reference_moving(now),
                self.collision.closest))
        if self._ticks % PATH_EVERY == 0 and previous is not None:
            self.outputs.paths.add(now, previous.reference, result.measured_pose)  # r_n, f(q_n)
        self.outputs.references.publish(now, self.controller.dt, result)

    def _resolve_rest_pose(self) -> None:
        if self.parameters.values['rest_pose'] is None:
            # Make the rest pose in use visible (and settable) as the parameter.
            self.set_parameters([Parameter('rest_pose', Parameter.Type.DOUBLE_ARRAY,
                                           [float(v) for v in self.controller.theta])])
            self._settings_due = False
        self.state = ControllerState.HOLDING

    def _state_after(self, result, now: float) -> ControllerState:
        closest = self.collision.closest if self.collision.constrained else None
        state, warning = state_after_tick(result, self.state,
                                          self.controller.reference_moving(now), closest)
        if warning:
            self.warnings.warn('reach', warning)
        return state

    # -- outputs --------------------------------------------------------------------------------

    def _publish_statuses(self, statuses: list) -> None:
        self.outputs.statuses(statuses)

    def publish_zero(self) -> None:
        """Command the arm to stop: zero velocity (or, on a position interface, to hold)."""
        self.outputs.stop(self.controller.theta if self.controller.seeded else self.measured.q)

    def _publish_diagnostics(self) -> None:
        self.outputs.diagnostics(controller_diagnostics(
            self.state, self.model.robot_name, stamp=self.get_clock().now().to_msg(),
            joint_state_timeout=self.measured.timeout, last_warning=self.warnings.latest,
            tick_times=self.tick_times.take(), timer_ticks=self.periods.ticks,
            missed_periods=self.periods.missed_periods, result=self.last_result,
            extra=avoidance_diagnostics(self.collision)))

    def shutdown(self) -> None:
        """Send the final stop command and give DDS a moment to deliver it."""
        self.publish_zero()
        self.outputs.command_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.5))


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik ik_controller``."""
    sys.exit(run_node(IKControllerNode, args))


if __name__ == '__main__':
    main()
