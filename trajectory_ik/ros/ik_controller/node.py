"""The ``ik_controller`` node: hand waypoints in, joint velocity commands out.

Wiring and the tick around :class:`~trajectory_ik.core.tracking_controller.TrackingController`.
Inputs are taken by :mod:`.joint_states`, :mod:`.references` and
:mod:`trajectory_ik.ros.obstacle_messages`, lock-step ticks decided by
:class:`~.joint_states.LockstepTicks`, parameters declared and applied by :mod:`.parameters`,
outputs published by :mod:`.outputs`; :class:`ControlTimer` keeps the timer's books (periods it
skipped, the work it runs between ticks). One tick's data flow: docs/architecture.md; topics:
docs/topics.md.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Callable, Optional, Sequence

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
import rclpy
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.collision.build import AvoidanceBuild
from trajectory_ik.core.collision.settings import CollisionSettings
from trajectory_ik.core.declarations import from_values
from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros import names
from trajectory_ik.ros.ik_controller.joint_states import JointStateInput
from trajectory_ik.ros.ik_controller.joint_states import LockstepTicks
from trajectory_ik.ros.ik_controller.joint_states import MeasuredJoints
from trajectory_ik.ros.ik_controller.loop_health import LoopHealth
from trajectory_ik.ros.ik_controller.loop_health import skipped_periods
from trajectory_ik.ros.ik_controller.outputs import avoidance_diagnostics
from trajectory_ik.ros.ik_controller.outputs import controller_diagnostics
from trajectory_ik.ros.ik_controller.outputs import ControllerOutputs
from trajectory_ik.ros.ik_controller.outputs import PATH_EVERY
from trajectory_ik.ros.ik_controller.outputs import TickTimes
from trajectory_ik.ros.ik_controller.parameters import controller_declarations
from trajectory_ik.ros.ik_controller.parameters import controller_settings
from trajectory_ik.ros.ik_controller.parameters import ControllerNodeOptions
from trajectory_ik.ros.ik_controller.parameters import ParameterChanges
from trajectory_ik.ros.ik_controller.references import ReferenceInputs
from trajectory_ik.ros.ik_controller.state import ControllerState
from trajectory_ik.ros.ik_controller.state import state_after_tick
from trajectory_ik.ros.ik_controller.status import TrajectoryProgress
from trajectory_ik.ros.obstacle_messages import declare_obstacle_parameters
from trajectory_ik.ros.obstacle_messages import ObstacleInputs
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.robot_description import declare_robot
from trajectory_ik.ros.robot_description import within_joint_limits
from trajectory_ik.ros.throttled_log import LOG_THROTTLE_S
from trajectory_ik.ros.throttled_log import ThrottledWarnings


@dataclass
class PeriodicJob:
    """Work run every ``period`` [s] from the control timer, due next at ``due`` (monotonic)."""

    period: float
    due: float
    run: Callable


class ControlTimer:
    """Counts the control timer's periods, and those it skipped (a busy machine, a long tick).

    Args:
        period: the control period Δt [s].
        jobs: work to run right after a tick, at most one per period, so the slack before the
            next period absorbs it (on timers of their own they would make the next tick late);
            in lock-step, from the timer that watches for a lost simulator.

    Attributes:
        ticks: timer callbacks so far.
        missed_periods: periods skipped so far.
    """

    def __init__(self, period: float, jobs: Sequence[PeriodicJob] = ()):
        self.period = period
        self.jobs = list(jobs)
        self.ticks = 0
        self.missed_periods = 0
        self._last: Optional[float] = None

    def count(self, now: float) -> None:
        """Count a timer callback at monotonic time ``now`` [s]."""
        if self._last is not None:
            self.missed_periods += skipped_periods(now - self._last, self.period)
        self._last = now
        self.ticks += 1

    def run_due_job(self, now: float) -> None:
        """Run the first job that is due (at most one: spread, not stacked)."""
        for job in self.jobs:
            if now >= job.due:
                job.due = job.due + job.period if job.due + job.period > now else now + job.period
                job.run()
                return


PATH_PERIOD_S = 0.5
DIAGNOSTICS_PERIOD_S = 1.0
#: In lock-step, how often a timer looks for a lost simulator and runs the periodic jobs [s].
LOCKSTEP_WATCH_S = 0.02
#: How the warning names why a self-collision pair is left out.
REASON_WORDS = {'always': 'in almost every pose', 'default': 'in the default pose',
                'start': 'in the start pose'}


class IKControllerNode(Node):
    """Turns timed hand waypoints into joint velocity commands (see docs/topics.md).

    Attributes:
        model: the :class:`~trajectory_ik.core.robot_model.RobotModel` controlled.
        controller: the :class:`TrackingController`; collision: the
        :class:`~trajectory_ik.core.collision.build.AvoidanceBuild` of its collision avoidance
        (built in the background; the arm holds until it is ready); obstacles: the
        :class:`ObstacleInputs` it avoids.
        measured: the :class:`MeasuredJoints`; progress: the :class:`TrajectoryProgress`.
        state: a :class:`ControllerState`.
        timer: the control timer (None in lock-step); periods: its bookkeeping;
        lockstep_ticks: the :class:`LockstepTicks` (None off lock-step).
        last_result: the last tick's :class:`~trajectory_ik.core.tick_result.TickResult`.
    """

    def __init__(self, **kwargs):
        super().__init__('ik_controller', **kwargs)
        self.parameters, self.model, urdf_directory = declare_robot(self)
        self.options = from_values(ControllerNodeOptions, self.parameters.declare(
            controller_declarations(), dof=self.model.dof,
            checks={'rest_pose': within_joint_limits(self.model)}))
        self.lockstep = self.options.lockstep
        values = self.parameters.values
        fixed = declare_obstacle_parameters(self, base_frame=self.model.base_frame)
        self.collision = AvoidanceBuild(self.model, from_values(CollisionSettings, values), fixed,
                                        urdf_directory=urdf_directory)
        self.controller = TrackingController(self.model, 1.0 / self.options.control_rate,
                                             controller_settings(values))
        self._start_pose_seen = False
        self.measured = MeasuredJoints(self.options.joint_state_timeout, self.lockstep)
        self.changes = ParameterChanges(values, self.controller, self.collision, self.measured)
        self.parameters.check_batch_with(self.changes.error)
        self.add_post_set_parameters_callback(self.changes.taken)
        self.warnings = ThrottledWarnings(self.get_logger())
        # The obstacles: taken at the next tick (the avoidance swaps them in between ticks).
        self.obstacles = ObstacleInputs(fixed, self.model.base_frame,
                                        self.model.tree.subtree_links(self.model.base_frame),
                                        place=self.collision.set_obstacles, warnings=self.warnings)
        self.joint_states = JointStateInput(self.model, self.controller, self.measured,
                                            self.warnings)
        self.progress = TrajectoryProgress()
        self.state = ControllerState.WAITING
        self.last_result = None
        self._ticks = 0
        self.tick_times = TickTimes()
        self.health = LoopHealth(self.controller.dt)
        self._create_topics()
        listeners = self.outputs.command_pub.get_subscription_count
        self.lockstep_ticks = LockstepTicks(self.measured, listeners) if self.lockstep else None
        now = time.monotonic()
        self.periods = ControlTimer(self.controller.dt, [
            PeriodicJob(DIAGNOSTICS_PERIOD_S, now + 1.0, self._publish_diagnostics),
            PeriodicJob(PATH_PERIOD_S, now + PATH_PERIOD_S, self.outputs.publish_paths)])
        if self.lockstep:   # ticks come with joint states; a timer only watches and reports
            self.create_timer(LOCKSTEP_WATCH_S, self._watch_lockstep,
                              clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.timer = None if self.lockstep else self.create_timer(self.controller.dt,
                                                                  self._on_timer)
        for fix in self.model.tree.fixes:
            self.get_logger().info(f'the robot description: {fix}')
        self.get_logger().info(
            f'controlling {self.model.robot_name}: joints {self.model.joint_names}, '
            f'{self.model.base_frame} -> {self.model.tip_frame}, '
            f'{self.options.control_rate:g} Hz' + (' (lockstep)' if self.lockstep else ''))

    def _create_topics(self) -> None:
        self.outputs = ControllerOutputs(
            self, self.model, position_interface=self.options.command_interface == 'position',
            every_tick=self.lockstep, pose_every=round(
                self.options.control_rate / min(self.options.reference_rate,
                                                self.options.control_rate)))
        self.references = ReferenceInputs(
            self.controller, self.measured, self.progress, self.outputs, self.warnings,
            self.get_logger(), self.parameters.values, immediate=self.lockstep)
        guarded = self.warnings.guarded
        # Off lock-step a joint state only becomes q_n (the timer ticks); in lock-step it ticks.
        self.create_subscription(
            JointState, names.JOINT_STATES_TOPIC, guarded(
                self._on_lockstep_joint_state if self.lockstep else self.joint_states.take,
                'joint state'), names.RELIABLE, raw=True)
        references = self.references
        for kind, topic, take, what in (
                (MultiDOFJointTrajectory, '~/trajectory', references.trajectory, 'trajectory'),
                (PoseStamped, '~/target_pose', references.target_pose, 'target pose'),
                (TwistStamped, '~/target_twist', references.target_twist, 'target twist')):
            self.create_subscription(kind, topic, guarded(
                lambda msg, take=take: self._take_reference(take, msg), what), names.RELIABLE)
        self.create_subscription(MarkerArray, '~/obstacles',
                                 guarded(self.obstacles.take, 'obstacles'), names.RELIABLE)

    # -- inputs ---------------------------------------------------------------------------------

    def _on_lockstep_joint_state(self, data: bytes) -> None:
        if self.joint_states.take(data):
            stamp = self.lockstep_ticks.due()
            if stamp is not None:
                self._tick(stamp)

    def _now(self) -> float:
        if self.lockstep and self.measured.stamp is not None:
            return self.measured.stamp
        clock = self.get_clock()
        if clock.ros_time_is_active:        # use_sim_time: /clock
            return clock.now().nanoseconds * 1e-9
        return time.time()   # what the ROS clock reads then, without building a Time

    def _take_reference(self, take, msg) -> None:
        # A trajectory, target pose or twist, at the controller's time now.
        self.state = take(msg, self._now(), self.state)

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
        if self.lockstep_ticks.gone():
            self._go_stale()
        self.periods.run_due_job(time.monotonic())

    def _go_stale(self) -> None:
        if self.state != ControllerState.STALE:
            self.warnings.warn('stale', f'no joint state for {self.measured.timeout:g} s: '
                               'commanding zero velocity')
            self.outputs.statuses(self.progress.aborted(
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
            self.outputs.statuses(self.progress.aborted(f'internal error {exc!r}'))
            self.get_logger().error(f'control tick failed, commanding zero: {exc!r}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
        self.tick_times.add(time.perf_counter() - started)

    def _tick_unguarded(self, now: float) -> None:
        controller, measured = self.controller, self.measured
        reason = measured.take_resync_reason(fault=self.state == ControllerState.FAULT,
                                             stale=self.state == ControllerState.STALE)
        if reason is not None and controller.seeded:
            self.get_logger().info(f'{reason}: holding at the measured pose',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            self.outputs.statuses(self.progress.aborted(reason))
            controller.seed(measured.q, now)
            self.state = ControllerState.HOLDING
        self.changes.apply()   # between ticks, never in the middle of one
        if not self._collision_usable(now):
            self.publish_zero()   # the arm holds while its collision model is built
            return
        self.state = self.references.collect(self.state)
        first = not controller.seeded
        stamp = self._stamp_of_state(now)
        result = controller.tick(now, measured.q, stamp=stamp)
        self.health.commanded(now, 0.0 if stamp is None else now - stamp)
        if first:
            self._resolve_rest_pose()
        self.state, warning = state_after_tick(result, self.state,
                                               controller.reference_moving(now), self.collision)
        if warning:
            self.warnings.warn('reach', warning)
        previous, self.last_result = self.last_result, result
        self.outputs.command(result.theta if self.outputs.position_interface
                             else result.command)
        self._ticks += 1
        if self.progress.active is not None:
            self.outputs.statuses(self.progress.observe(
                result, now, not controller.reference_moving(now), self.collision.closest))
        if self._ticks % PATH_EVERY == 0 and previous is not None:
            self.outputs.paths.add(now, previous.reference, result.measured_pose)  # r_n, f(q_n)
        self.outputs.references.publish(now, self.controller.period, result,
                                        self.controller.hand_state_now)

    def _stamp_of_state(self, now: float):
        """The joint state's stamp, when it is in the clock the controller runs on.

        Not zero, not in the future, not older than the timeout (it tells the loop's delay).
        """
        stamp = self.measured.stamp
        if stamp is None or not 0.0 <= now - stamp <= self.measured.timeout:
            return None
        return stamp

    def _collision_usable(self, now: float) -> bool:
        """Whether the tick may go on: avoidance off, or built (taken over here when new)."""
        collision = self.collision
        if collision.poll():
            self.controller.collision_avoidance = collision.avoidance
            bodies = collision.avoidance.collision.bodies
            self.get_logger().info(
                f'collision model built in {collision.build_time:.2f} s: {len(bodies)} bodies, '
                f'{len(collision.avoidance.checked_pairs)} pairs checked')
            if collision.error:
                self.get_logger().warn(collision.error)
        if collision.holding:
            self._hold_for_collision_model()
            return False
        if self.state == ControllerState.PREPARING:
            self.state = ControllerState.HOLDING
            if self.controller.seeded:   # switched on at run time: on from where the arm is
                self.controller.seed(self.measured.q, now)
        if collision.ready and collision.wanted and not self._start_pose_seen:
            self._start_pose_seen = True
            left_out = collision.leave_out_pairs_at(self.measured.q)
            if left_out:
                self.get_logger().warn(
                    'self-collision pairs left out, within the safety distance '
                    f'({collision.settings.safety_distance:g} m) ' + ', '.join(
                        f'{a} – {b} ({REASON_WORDS[reason]})' for a, b, reason in left_out))
        return True

    @property
    def fatal_error(self):
        """Why the node must stop, or None: its collision model could not be built at start.

        Its ``main`` exits with status 1 and this sentence. Switched on at run time, a failed
        build switches avoidance off again instead (the arm keeps holding).
        """
        collision = self.collision
        if collision.error is not None and collision.avoidance is None and \
                not self.controller.seeded:
            return TrajectoryIKError(f'cannot build the collision model: {collision.error} '
                                     '(with collision_avoidance false the node reads no collision '
                                     'geometry)')
        return None

    def _hold_for_collision_model(self) -> None:
        collision = self.collision
        if collision.error is not None:
            if self.controller.seeded:
                self.get_logger().error(f'cannot build the collision model: {collision.error};'
                                        ' collision_avoidance is false again')
                self.set_parameters([Parameter('collision_avoidance', value=False)])
            self.state = ControllerState.FAULT
            return
        if self.state != ControllerState.PREPARING:
            self.outputs.statuses(self.progress.aborted(
                'collision avoidance was switched on: the arm holds while its collision model '
                'is built'))
            self.state = ControllerState.PREPARING

    def _resolve_rest_pose(self) -> None:
        if self.parameters.values['rest_pose'] is None:
            # Make the rest pose in use visible (and settable) as the parameter.
            self.set_parameters([Parameter('rest_pose', Parameter.Type.DOUBLE_ARRAY,
                                           [float(v) for v in self.controller.theta])])
            self.changes.due = False   # the value in use already
        self.state = ControllerState.HOLDING

    # -- outputs --------------------------------------------------------------------------------

    def publish_zero(self) -> None:
        """Command the arm to stop: zero velocity (or, on a position interface, to hold).

        With ``max_joint_jerk`` set, each call is the next command of a ramp to zero within the
        limits (:meth:`TrackingController.halt`).
        """
        if self.outputs.position_interface or not self.controller.command_rate.active:
            self.outputs.stop(self.controller.theta if self.controller.seeded
                              else self.measured.q)
        else:
            self.outputs.command(self.controller.halt())

    def _publish_diagnostics(self) -> None:
        warning = self.health.warning()
        if warning:
            self.get_logger().warning(warning)
        compensation = self.controller.compensation
        health = self.health.figures(compensation.response.estimate, compensation.lead)
        self.outputs.diagnostics(controller_diagnostics(
            self.state, self.model.robot_name, stamp=self.get_clock().now().to_msg(),
            joint_state_timeout=self.measured.timeout, last_warning=self.warnings.latest,
            tick_times=self.tick_times.take(), timer_ticks=self.periods.ticks,
            missed_periods=self.periods.missed_periods, result=self.last_result,
            extra={**health, **avoidance_diagnostics(self.collision)}))

    def shutdown(self) -> None:
        """Stop the arm and give DDS a moment to deliver the last command.

        With ``max_joint_jerk`` set the stop ramps to zero within the limits, one command a
        control period, for at most the rate limiter's ``stop_time()`` in commands; then zero.
        The bound counts commands, not wall time: a drive checks each command against the one
        before, so a ramp cut short by a slow machine's late wake-ups would end in a jump.
        """
        rate = self.controller.command_rate
        if rate.active and not self.outputs.position_interface:
            period = self.controller.dt
            start = time.monotonic()
            commands = math.ceil(rate.stop_time() / period) + 1
            for sent in range(1, commands + 1):
                if rate.at_rest:
                    break
                self.outputs.command(self.controller.halt())
                time.sleep(max(start + sent * period - time.monotonic(), 0.0))
        self.outputs.stop(self.controller.theta if self.controller.seeded else self.measured.q)
        self.outputs.command_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.5))


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik ik_controller``."""
    sys.exit(run_node(IKControllerNode, args))
