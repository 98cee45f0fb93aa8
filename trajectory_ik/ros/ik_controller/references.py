"""What sets ik_controller's hand reference: trajectories, streamed target poses and twists.

Each message is refused while the controller cannot take a new reference (no joint state yet,
stale ones, its collision model still being built); otherwise it goes to the controller: a
trajectory through :class:`~trajectory_ik.ros.ik_controller.trajectory_intake.TrajectoryIntake`
(checked, in base_frame, converted in the background when big), a target pose or twist
checked and turned into arrays (:func:`target_pose`, :func:`target_twist`). What becomes of each
trajectory goes out as statuses on ``~/trajectory_status``
(:class:`~trajectory_ik.ros.ik_controller.status.TrajectoryProgress`); a streamed target aborts
the trajectory it replaces.

Each method of :class:`ReferenceInputs` returns the controller's state afterwards: TRACKING once
a new reference is taken, else the state it was given.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.conversions import vector_array
from trajectory_ik.ros.ik_controller.joint_states import MeasuredJoints
from trajectory_ik.ros.ik_controller.outputs import ControllerOutputs
from trajectory_ik.ros.ik_controller.state import ControllerState
from trajectory_ik.ros.ik_controller.status import TrajectoryProgress
from trajectory_ik.ros.ik_controller.trajectory_intake import IntakeOutcome
from trajectory_ik.ros.ik_controller.trajectory_intake import TrajectoryIntake
from trajectory_ik.ros.throttled_log import LOG_THROTTLE_S
from trajectory_ik.ros.throttled_log import ThrottledWarnings


class TargetError(TrajectoryIKError):
    """A streamed target that cannot be used."""


def _check_frame(frame: str, model, what: str, *, tip: bool) -> None:
    if frame in ('', model.base_frame) or (tip and frame == model.tip_frame):
        return
    wanted = f"base_frame '{model.base_frame}'"
    if tip:
        wanted += f" or tip_frame '{model.tip_frame}'"
    raise TargetError(f"{what} rejected: frame_id '{frame}' is not {wanted}")


def target_pose(msg, model) -> tuple:
    """(position [m], unit quaternion xyzw) of a geometry_msgs/PoseStamped.

    Raises:
        TargetError: another frame than base_frame, non-finite values, a zero quaternion.
    """
    _check_frame(msg.header.frame_id, model, 'target pose', tip=False)
    position, orientation = pose_arrays(msg.pose)
    norm = float(np.linalg.norm(orientation))
    if not (np.all(np.isfinite(position)) and math.isfinite(norm)) or norm < 1e-6:
        raise TargetError('target pose rejected: non-finite position or zero quaternion')
    return position, orientation / norm


def target_twist(msg, model) -> tuple:
    """(linear [m/s], angular [rad/s], whether in the tip's axes) of a TwistStamped.

    Raises:
        TargetError: a frame other than base_frame or tip_frame, non-finite values.
    """
    _check_frame(msg.header.frame_id, model, 'target twist', tip=True)
    linear, angular = vector_array(msg.twist.linear), vector_array(msg.twist.angular)
    if not (np.all(np.isfinite(linear)) and np.all(np.isfinite(angular))):
        raise TargetError('target twist rejected: non-finite values')
    return linear, angular, msg.header.frame_id == model.tip_frame


class ReferenceInputs:
    """Trajectory, target-pose and target-twist messages into the controller.

    Args:
        controller: the controller.
        measured: its measured joints (a trajectory's frame is placed at q).
        progress: the trajectory followed, whose statuses are published.
        outputs: the node's publishers (statuses, waypoint markers).
        warnings: where rejections are said.
        logger: an rclpy logger (a new trajectory is logged, throttled).
        values: the parameter values in use by name (``max_start_delay`` [s]).
        immediate: convert every trajectory at once, never in the background (lock-step).

    Attributes:
        intake: the :class:`TrajectoryIntake`.
    """

    def __init__(self, controller: TrackingController, measured: MeasuredJoints,
                 progress: TrajectoryProgress, outputs: ControllerOutputs,
                 warnings: ThrottledWarnings, logger, values: dict, immediate: bool = False):
        self._controller = controller
        self._measured = measured
        self._progress = progress
        self._outputs = outputs
        self._warnings = warnings
        self._logger = logger
        self._values = values
        self._immediate = immediate
        self.intake = TrajectoryIntake(controller)
        self._pending_sequence = 0   # of the trajectory converted in the background

    def unusable(self, state: ControllerState) -> Optional[str]:
        """Why a new reference cannot be taken in ``state`` (no or stale joint states), or None."""
        if state == ControllerState.PREPARING:
            return ('collision avoidance is not ready: its collision model is being built '
                    '(the arm holds)')
        if not self._controller.seeded:
            return 'no joint state received yet'
        if state in (ControllerState.STALE, ControllerState.FAULT):
            return f'joint states are stale (none for {self._measured.silence():.2f} s)'
        return None

    def trajectory(self, msg, now: float, state: ControllerState) -> ControllerState:
        """Take a MultiDOFJointTrajectory received at controller time ``now`` [s]."""
        sequence = self._progress.count()
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        problem = self.unusable(state)
        if problem:
            return self._decided(sequence, IntakeOutcome(stamp, error=problem), state)
        outcome = self.intake.receive(msg, now, max_start_delay=self._values['max_start_delay'],
                                      q=self._measured.q, immediate=self._immediate)
        if outcome is None:
            self._pending_sequence = sequence   # converted in the background
            return state
        return self._decided(sequence, outcome, state)

    def collect(self, state: ControllerState) -> ControllerState:
        """Install a trajectory converted in the background, if one is ready (call per tick)."""
        outcome = self.intake.collect()
        if outcome is None:
            return state
        return self._decided(self._pending_sequence, outcome, state)

    def _decided(self, sequence: int, outcome: IntakeOutcome,
                 state: ControllerState) -> ControllerState:
        if outcome.error:
            self._warnings.warn('trajectory', f'trajectory rejected: {outcome.error}')
            self._outputs.statuses(self._progress.rejected(outcome.stamp, sequence,
                                                           outcome.error))
            return state
        waypoints = outcome.trajectory.waypoints
        for note in outcome.trajectory.notes:
            self._warnings.warn('trajectory_note', f'trajectory: {note}')
        if outcome.late > 1e-9:
            self._warnings.warn('trajectory_past', f'trajectory start stamp is '
                                f'{outcome.late:.3f} s in the past: starting it now')
        self._outputs.statuses(self._progress.accepted(outcome.stamp, sequence,
                                                       len(waypoints.times), outcome.start))
        self._outputs.waypoints(waypoints.positions)
        self._logger.info(f'new trajectory: {len(waypoints.times)} points over '
                          f'{waypoints.times[-1]:.2f} s', throttle_duration_sec=LOG_THROTTLE_S)
        return ControllerState.TRACKING

    def target_pose(self, msg, now: float, state: ControllerState) -> ControllerState:
        """Take a PoseStamped received at controller time ``now`` [s]: approach it."""
        controller = self._controller
        try:
            position, orientation = target_pose(msg, controller.model)
            self._refuse_if_unusable('target pose', state)
        except TargetError as exc:
            self._warnings.warn('target', str(exc))
            return state
        # As for trajectories: position-only tracking keeps the hand's orientation.
        track = controller.settings.track_orientation
        controller.set_target_pose(now, position, orientation if track else None)
        return self._streamed('a streamed target pose')

    def target_twist(self, msg, now: float, state: ControllerState) -> ControllerState:
        """Take a TwistStamped received at controller time ``now`` [s]: jog at it."""
        controller = self._controller
        try:
            linear, angular, in_tip_frame = target_twist(msg, controller.model)
            self._refuse_if_unusable('target twist', state)
        except TargetError as exc:
            self._warnings.warn('twist', str(exc))
            return state
        if not controller.settings.track_orientation:
            angular = np.zeros(3)   # position-only: the hand keeps its orientation
        controller.set_target_twist(now, linear, angular, in_tip_frame=in_tip_frame)
        return self._streamed('jogging')

    def _refuse_if_unusable(self, what: str, state: ControllerState) -> None:
        problem = self.unusable(state)
        if problem:
            raise TargetError(f'{what} ignored: {problem}')

    def _streamed(self, by: str) -> ControllerState:
        self._outputs.statuses(self._progress.aborted(f'replaced by {by}'))
        return ControllerState.TRACKING
