"""The tracking controller: a hand reference in, joint velocity commands out, one tick at a time.

It keeps the note's "virtual trajectory" θ_n, seeded from the first measured joint angles, and
each tick (period Δt) does §3:

    r_{n+1} = traj((n+1)Δt)
    Δr      = r_{n+1} − f(θ_n)     (model_correction, the default: no drift)
            = r_{n+1} − r_n        (the note's literal form)
    Δθ      = the step of :func:`differential_ik.solve_step` (damping, weights, pullback, limits)
    θ_{n+1} = θ_n + Δθ
    ω       = Δθ/Δt + K_q (θ_n − q_n)   then scaled into the velocity limits and clipped so that
                                        one period never carries a joint past a position limit.

On an arm that answers late and softly, the tick commands for the moment its command takes
effect (:mod:`.loop_compensation`: the reference sampled L ahead, the lag's inverse fed
forward, q_n compared with θ where it was when q_n was measured); with ``max_joint_jerk`` every
command it sends keeps the velocity, acceleration and jerk limits (:mod:`.command_rate`).

Far from the reference (out of reach, at a joint limit or the safety distance, after a jump),
the arm rests rather than creep, brakes ahead of the hand's closest approach, and the step is
damped enough not to swing across a singularity (:data:`REACH_CHECK_M`).

No ROS here: the node feeds it measurements and times and publishes what it returns.
"""
from __future__ import annotations

from dataclasses import replace
import math
from typing import Optional

import numpy as np
import pinocchio as pin

from trajectory_ik.core.command_rate import CommandRate
from trajectory_ik.core.controller_settings import ControllerSettings
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import pullback_where_lost
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.kernels.tick import encoder_offsets
from trajectory_ik.core.kernels.tick import encoder_steps
from trajectory_ik.core.kernels.tick import hand_displacement
from trajectory_ik.core.kernels.tick import joint_motion
from trajectory_ik.core.kernels.tick import rest_deadband
from trajectory_ik.core.kernels.tick import step_bounds
from trajectory_ik.core.kernels.tick import step_shortfall
from trajectory_ik.core.loop_compensation import LoopCompensation
from trajectory_ik.core.loop_compensation import MAX_ELAPSED_PERIODS
from trajectory_ik.core.references.hand_reference import fold_first_waypoint
from trajectory_ik.core.references.hand_reference import HandReference
from trajectory_ik.core.references.hand_reference import Waypoints
from trajectory_ik.core.references.streamed import TwistJog
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.references.trajectory import HandTrajectory
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.core.tick_result import TickResult


# A tick this close to one period after the last is on time [s] (lock-step: the difference is
# rounding).
ON_TIME_S = 1e-9
# Beyond this, after a step, from a reference at rest, a step is taken only if it really brings
# the virtual hand closer (an arm at the edge of its reach, a joint limit, the safety distance
# rests instead of creeping; a moving reference is followed as far as it can be), and from any
# reference the joints brake ahead of where the hand would pass its closest approach [m] ...
REACH_CHECK_M = 1e-3
# ... by at least this share of the distance it moves the hand.
CLOSER_SHARE = 0.2
# While that far, the damping is at least √(FAR_DAMPING · reach · |Δr|): see _far_damping.
FAR_DAMPING = 2.0
# Orientation counts in that distance at this many metres a radian (track_orientation).
ORIENTATION_LENGTH_M = 0.1
# A jog keeps its reference within this of the virtual hand, so a hand held back (a joint
# limit, the workspace's edge) is not left behind and does not jump once free [m].
JOG_LEAD_M = 0.002


def _clamp_norm(vector: np.ndarray, largest: float) -> None:
    """Scale ``vector`` in place down to norm ``largest`` if it is longer."""
    norm = math.sqrt(vector.dot(vector))   # np.linalg.norm's arithmetic, without its wrapper
    if norm > largest:
        vector *= largest / norm


def correction_share(gain: float, periods: float) -> float:
    """The share of the virtual hand's distance closed by a tick planned for ``periods`` Δt.

    ``gain`` (correction_gain) is the share one control period Δt closes; a tick planned for k
    periods closes k times that, up to all of it (k·g ≤ 1: a 1 kHz controller ticked by a
    500 Hz drive's states closes 2g per tick). Each step falls short of its Δr by the share the
    damping takes, and the hand trails a moving reference by that shortfall over the share
    closed, so k·g keeps the trail a controller ticked at its own rate has. It had closed
    1 − (1 − g)^k, what k of its periods close of a distance that stands still: 0.75 for 1.0
    at the default, and the hand trailed 1.3× as far (PyBullet's KUKA iiwa on a circle, 0.25
    against 0.19 µm).
    """
    return min(gain * periods, 1.0)


class TrackingController:
    """Differential-IK tracking of a hand reference (see the module docstring).

    Args:
        model: the :class:`RobotModel` of the arm.
        control_period: Δt [s].
        settings: initial :class:`ControllerSettings`.
        collision_avoidance: an optional
            :class:`~trajectory_ik.core.collision.avoidance.CollisionAvoidance`, consulted
            right after each IK step (None: no collision avoidance).

    Attributes:
        theta: θ_n, the virtual trajectory [rad] (None until seeded).
        omega: ω_n [rad/s].
        reference: the :class:`~.hand_reference.HandReference` traj(t) comes from.
        time: the time of the last tick [s].
        measured_joints: q_n of the last tick (None before it).
        collision_avoidance: as given.
        compensation: the :class:`~.loop_compensation.LoopCompensation` of the loop's delay
            and lag; command_rate: the :class:`~.command_rate.CommandRate` of its commands.
    """

    def __init__(self, model: RobotModel, control_period: float,
                 settings: Optional[ControllerSettings] = None, collision_avoidance=None):
        if not control_period > 0.0 or not math.isfinite(control_period):
            raise ValueError(f'control_period must be a positive number of seconds, '
                             f'not {control_period}')
        self.model = model
        self.dt = float(control_period)
        self.settings = settings or ControllerSettings()
        self.collision_avoidance = collision_avoidance
        self.theta: Optional[np.ndarray] = None
        self.omega = np.zeros(model.dof)
        self.reference = HandReference(self.dt)
        self.measured_joints: Optional[np.ndarray] = None
        self.compensation = LoopCompensation(model.dof, self.dt)
        self.command_rate = CommandRate(model.dof, self.dt, model.limits.velocity)
        self.command_rate.configure(self.settings.max_joint_acceleration,
                                    self.settings.max_joint_jerk)
        self._previous_reference: Optional[HandState] = None
        self._blend_from: Optional[ControllerSettings] = None   # settings being faded out
        self._blend_start = 0.0
        self.time: Optional[float] = None

    # -- state ----------------------------------------------------------------------------------

    @property
    def period(self) -> float:
        """The time the last tick planned its command to be held for [s].

        Δt, or the measured time between ticks where they steadily come at another
        (:attr:`.LoopCompensation.period`).
        """
        return self.compensation.period

    @property
    def seeded(self) -> bool:
        """Whether θ_n has been seeded from a measurement."""
        return self.theta is not None

    @property
    def reference_source(self):
        """Where the reference comes from: a HandTrajectory, PoseTargetFollower or TwistJog."""
        return self.reference.source

    def seed(self, q: np.ndarray, t: float) -> None:
        """Start the virtual trajectory at the measured angles ``q`` and hold the hand there."""
        self.theta = self.model.limits.clip(np.array(q, dtype=float))
        self.omega = np.zeros(self.model.dof)
        # The encoders' steps, learnt from the measurements (the feedback's deadband at rest),
        # and each joint's offset from the virtual trajectory within them.
        self._last_measured = np.array(q, dtype=float)
        self._encoder_step = np.zeros(self.model.dof)
        self._encoder_offset = np.zeros(self.model.dof)
        self._measured_at = np.empty(self.model.dof)
        self._theta_seen = np.empty(self.model.dof)
        self._far = False   # the last tick's residual was past REACH_CHECK_M
        self.compensation.restart()
        if self.settings.rest_pose is None:
            self.settings = replace(self.settings, rest_pose=self.theta.copy())
        self.hold(t)

    def _hand_at(self, q: np.ndarray) -> HandState:
        """The hand f(q) at rest."""
        pose = self.model.forward_kinematics(q)
        return HandState.at_rest(pose.translation, quaternion_from_rotation(pose.rotation))

    def virtual_hand(self) -> HandState:
        """The virtual hand f(θ_n) at rest."""
        return self._hand_at(self.theta)

    def measured_hand(self) -> Optional[HandState]:
        """The measured hand f(q_n) of the last tick at rest (None before the first)."""
        return None if self.measured_joints is None else self._hand_at(self.measured_joints)

    def reference_moving(self, t: float) -> bool:
        """Whether the reference still moves at ``t`` (or a trajectory waits to start)."""
        return self.reference.moving(t)

    def hand_state_now(self, t: float) -> HandState:
        """The reference at time ``t``."""
        return self.reference.sample(t)

    def hold(self, t: float) -> None:
        """Stop where the virtual hand is now: the reference becomes a fixed pose."""
        rest = self.virtual_hand()
        self.reference.hold(t, rest)
        self._previous_reference = rest
        self.time = t

    def update_settings(self, settings: ControllerSettings) -> None:
        """Apply new settings (call between ticks)."""
        if self.seeded and settings.rest_pose is None:
            settings = replace(settings, rest_pose=self.settings.rest_pose)
        self.reference.set_limits(self._follower_limits(settings), self._jog_limits(settings))
        if settings.track_orientation and not self.settings.track_orientation and self.seeded:
            # Start orientation tracking from where the hand points now, not from whatever
            # orientation the (position-only) reference happened to carry.
            previous = self._previous_reference
            self.reference.align_orientation(
                self.time, self.model.forward_kinematics(self.theta).rotation,
                None if previous is None else previous.rotation())
        if self.seeded and settings.settings_blend_time > 0.0:
            # Fade from what is in force now (itself perhaps a mix: restart from the new end).
            self._blend_from = self.settings
            self._blend_start = self.time
        self.settings = settings
        self.command_rate.configure(settings.max_joint_acceleration, settings.max_joint_jerk)

    @staticmethod
    def _follower_limits(s: ControllerSettings) -> dict:
        return dict(max_linear_speed=s.max_linear_speed,
                    max_linear_acceleration=s.max_linear_acceleration,
                    max_angular_speed=s.max_angular_speed)

    @staticmethod
    def _jog_limits(s: ControllerSettings) -> dict:
        return dict(max_linear_speed=s.max_hand_speed, max_angular_speed=s.max_hand_angular_speed,
                    max_linear_acceleration=s.max_linear_acceleration,
                    max_angular_acceleration=s.max_angular_acceleration, timeout=s.twist_timeout)

    # -- references -----------------------------------------------------------------------------

    def _waypoints(self, now: float, times, positions, orientations, linear_velocities,
                   angular_velocities, measured: Optional[HandState] = None) -> Waypoints:
        """The waypoints checked, a first one at time 0 folded into the first segment."""
        waypoints = Waypoints(times, positions, orientations, linear_velocities,
                              angular_velocities)
        if not self.seeded:
            return waypoints
        return fold_first_waypoint(waypoints, self.hand_state_now(now),
                                   measured or self.measured_hand(),
                                   self.settings.start_tolerance)

    def set_trajectory(self, start_time: float, times, positions, orientations=None, *,
                       linear_velocities=None, angular_velocities=None) -> float:
        """Replace the reference with timed waypoints (times relative to ``start_time``).

        The new trajectory begins from the reference's own state at ``start_time`` (pose and
        velocity), so the switch is smooth; a first waypoint at time 0 within
        ``start_tolerance`` of the reference or of the measured hand is folded into the first
        segment. A start in the past starts now (with the same relative times). Returns the
        start time used.

        Raises:
            TrajectoryError: bad waypoints (one sentence).
        """
        now = self.time if self.time is not None else start_time
        start = max(float(start_time), now)
        waypoints = self._waypoints(now, times, positions, orientations, linear_velocities,
                                    angular_velocities)
        # Built now, from the present reference, so the caller hears of errors at once.
        present = self.hand_state_now(now) if self.seeded else HandState.at_rest(
            np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        trajectory = waypoints.build(present, start)
        if start <= now + 1e-12 and self.seeded:
            self.reference.install(trajectory)   # it starts now: the reference now is its start
        else:
            self.reference.schedule(start, lambda at, state: waypoints.build(state, at))
        return start

    def prepare_trajectory(self, start_time: float, times, positions, orientations=None, *,
                           linear_velocities=None, angular_velocities=None,
                           measured_hand: Optional[HandState] = None
                           ) -> Optional[HandTrajectory]:
        """Build ahead of time the trajectory :meth:`set_trajectory` would start.

        Returns None if the present reference cannot be sampled ahead (a streamed target or a
        jog). Safe to call from another thread while ticks go on if ``measured_hand`` (from
        :meth:`measured_hand`, called in the control thread) is given, since the model's
        kinematics belong to the control thread; hand the result to
        :meth:`install_trajectory`.

        Raises:
            TrajectoryError: bad waypoints (one sentence).
        """
        if not self.seeded or not isinstance(self.reference_source, HandTrajectory):
            return None
        waypoints = self._waypoints(self.time, times, positions, orientations,
                                    linear_velocities, angular_velocities, measured_hand)
        return waypoints.build(self.hand_state_now(start_time), start_time)

    def install_trajectory(self, start_time: float, trajectory: HandTrajectory) -> None:
        """Switch to a trajectory from :meth:`prepare_trajectory` at ``start_time``.

        If the switch time has passed already, it switches now: both curves share pose and
        velocity at ``start_time``, so the step is only second order in the delay.
        """
        if self.time is not None and start_time <= self.time + 1e-12:
            self.reference.install(trajectory)
        else:
            self.reference.schedule(start_time, lambda at, state: trajectory)

    def set_target_pose(self, t: float, position: np.ndarray,
                        orientation: Optional[np.ndarray] = None) -> None:
        """Stream a single target pose, approached at the configured speed limits."""
        self.reference.follow_pose(t, position, orientation,
                                   self._follower_limits(self.settings))

    def set_target_twist(self, t: float, linear, angular, *, in_tip_frame: bool = False) -> None:
        """Jog the hand at a twist from ``t`` on, until it goes stale (``twist_timeout``).

        Args:
            t: now [s].
            linear: hand velocity [m/s].
            angular: angular velocity [rad/s] about the hand's origin.
            in_tip_frame: both are in the hand's own axes (else the base frame's).
        """
        linear = np.asarray(linear, dtype=float)
        angular = np.asarray(angular, dtype=float)
        if in_tip_frame:
            rotation = self.model.forward_kinematics(self.theta).rotation
            linear, angular = rotation @ linear, rotation @ angular
        self.reference.jog(t, linear, angular, self._jog_limits(self.settings))

    def _ik_step(self, s: ControllerSettings, reference: HandState, pose: pin.SE3,
                 jacobian: np.ndarray, previous: HandState):
        """Δr from r_n (``previous``) to r_{n+1} (``reference``); the IK step under ``s``.

        Returns ``(IKStep, shortfall)``, the part of Δr's position the step cannot make.
        """
        rows = 6 if s.track_orientation else 3
        delta_r = np.empty(rows)
        # Δr = the reference's own motion this tick (feed-forward) + the virtual hand's
        # distance from the reference (model correction; the literal note form has none).
        # A far reference (out of reach, after a jump) is closed at a speed it can brake from,
        # v ≤ √(2 a d): no overshoot under the joint acceleration limit, and each linearised
        # step stays small. Only a share of the distance is closed per control period
        # (correction_gain; 1 is dead-beat): a command held for k periods by a late tick
        # multiplies it by k, and the loop stays stable while k·gain < 2.
        gain = correction_share(s.correction_gain, self.period / self.dt)
        hand_displacement(reference.position, previous.position, pose.translation, self.period,
                          s.max_hand_speed, s.model_correction, gain,
                          s.max_hand_acceleration, delta_r)
        if rows == 6:
            delta_r[3:] = pin.log3(reference.rotation() @ previous.rotation().T)
            if s.model_correction:
                delta_r[3:] += gain * pin.log3(previous.rotation() @ pose.rotation.T)
            _clamp_norm(delta_r[3:], s.max_hand_angular_speed * self.period)
        aim = self.compensation.sag_aim(gain if s.model_correction else 0.0)
        if aim is not None and aim.shape == (rows,):   # (a cross-fade's other task: not aimed)
            delta_r += aim
        task_jacobian = jacobian[:rows]
        if rows == 6 and s.orientation_weight != 1.0:
            # Metres and radians in one least-squares task: the weight [m/rad] sets the trade
            # when both cannot be had (an arm with fewer than six joints, near a singularity).
            task_jacobian = task_jacobian.copy()
            task_jacobian[3:] *= s.orientation_weight
            delta_r[3:] *= s.orientation_weight
        lower, upper = self._step_bounds(s)
        # The settings are the IK step's too: it reads its own (IKSettings') fields by name.
        step_settings = self._far_damping(s, delta_r) if self._far else s
        ik = solve_step(task_jacobian, delta_r, self.theta, self.period, step_settings,
                        lower=lower, upper=upper)
        if self._far and not reference.resting:   # held at rest, the arm rests in any case
            self._pull_off_singularity(ik, task_jacobian, step_settings, lower, upper)
        if self.collision_avoidance is not None:
            # No pair near: the same step object back. Else a step no closer than allowed.
            ik = self.collision_avoidance.constrain(
                ik, task_jacobian, delta_r, self.theta, self.period, step_settings, lower,
                upper, self.omega, s.max_joint_acceleration)
        return ik, step_shortfall(delta_r, jacobian, ik.delta_theta)

    def _pull_off_singularity(self, ik, task_jacobian: np.ndarray, s: IKSettings,
                              lower: np.ndarray, upper: np.ndarray) -> None:
        """Add to ``ik``'s step the pullback where the damping has all but lost the task.

        Held out of reach, an arm rests on whichever side of its straight pose it came to, and
        the way back bends it on that side, perhaps into a joint limit (the xArm6 with a 6-D
        task: no null space to pull in). With :func:`pullback_where_lost` added it leaves
        toward its rest pose. Only while far from a moving reference: tracking closely nothing
        changes, and held at rest the arm rests whatever the step (the SVD would double the
        cost of a held tick).
        """
        pull = pullback_where_lost(task_jacobian, self.theta, self.period, s, ik.damping)
        if pull is not None:
            ik.delta_theta = np.clip(self.theta + ik.delta_theta + pull, lower, upper) - self.theta

    def _far_damping(self, s: ControllerSettings, delta_r: np.ndarray) -> IKSettings:
        """The step's settings of ``s``, ε raised to √(FAR_DAMPING · reach · |Δr|) [m] if larger.

        A far reference is closed at up to max_hand_speed (1.5 mm a tick at 1 kHz), and near a
        singularity the damped step then has a local gain of about ℓ·|Δr|/λ² a tick (ℓ: the
        arm's length): past 1, the joints step across the straight pose and back instead of
        settling (arm7 pushed out of reach at 1 m/s still swung 0.09 rad in the second after
        the reference stopped). With λ² ≥ 2·reach·|Δr| the gain stays below ½; a reference
        tracked closely (Δr a tenth of a millimetre a tick) keeps ε.
        """
        wanted = math.sqrt(FAR_DAMPING * self.model.reach * float(np.linalg.norm(delta_r[:3])))
        return IKSettings.of(s, epsilon=wanted) if wanted > s.epsilon else s

    def _step_bounds(self, s: ControllerSettings) -> tuple:
        """Return how far each joint may go this tick, as (lower, upper) positions.

        To its limit, but slowly enough near it to brake at the acceleration limit
        (v ≤ √(2 a d)); joints that would go further are locked and the others take over.
        """
        limits = self.model.limits
        lower = np.empty(self.model.dof)
        upper = np.empty(self.model.dof)
        step_bounds(self.theta, limits.lower, limits.upper, s.max_joint_acceleration,
                    self.period, lower, upper)
        return lower, upper

    def _blend_weight(self, t: float) -> float:
        """How far the cross-fade to the latest settings has come: 0 → 1 (smoothstep)."""
        if self._blend_from is None:
            return 1.0
        duration = self.settings.settings_blend_time
        x = 1.0 if duration <= 0.0 else (t - self._blend_start) / duration
        if x >= 1.0:
            self._blend_from = None
            return 1.0
        x = max(x, 0.0)
        return x * x * (3.0 - 2.0 * x)

    # -- the command --------------------------------------------------------------------------

    def _brings_closer(self, reference, pose, theta_next: np.ndarray) -> bool:
        """Whether θ_{n+1} brings the virtual hand closer to the reference than θ_n leaves it.

        Closer by :data:`CLOSER_SHARE` of how far it moves the hand (position, and with
        ``track_orientation`` the angle at :data:`ORIENTATION_LENGTH_M`): a step that creeps
        along the edge of the reach (or a limit, or the safety distance) does not.
        """
        after = self.model.forward_kinematics(theta_next)
        moved = float(np.linalg.norm(after.translation - pose.translation))
        now = float(np.linalg.norm(reference.position - pose.translation))
        then = float(np.linalg.norm(reference.position - after.translation))
        if self.settings.track_orientation:
            def angle(a, b):
                return ORIENTATION_LENGTH_M * float(np.linalg.norm(pin.log3(a.T @ b)))
            wanted = rotation_from_quaternion(reference.orientation)
            moved += angle(after.rotation, pose.rotation)
            now += angle(wanted, pose.rotation)
            then += angle(wanted, after.rotation)
        return now - then >= CLOSER_SHARE * moved

    def _would_pass_closest(self, target_time: float, pose: pin.SE3, jacobian: np.ndarray,
                            theta_next: np.ndarray, omega: np.ndarray,
                            acceleration: float) -> bool:
        """Whether braking from ω_{n+1} would carry the virtual hand past its closest approach.

        Braking at the acceleration limit a, that is. The hand's progress e·(J ω) (e: its
        distance to the reference; orientation rows weighted as in the step, with
        ``track_orientation``) is positive now and negative where the brake would stop the
        joints: at θ_{n+1} + ω·|ω|_∞/(2a) [rad], against the reference at the time they stop.
        A stretched arm pushed on toward a reference it cannot reach is where this happens:
        the damped step's gain peaks near its singularity, the joints gather speed toward the
        straight pose, and without braking ahead the acceleration limit carries them through
        it and back (a KUKA iiwa swung at 3.5 rad/s). A step that makes no progress now is left
        alone: it serves another row of the task.
        """
        speed = float(np.max(np.abs(omega)))
        if not speed > 0.0 or not math.isfinite(acceleration):
            return False
        stop = self.model.limits.clip(theta_next + omega * (speed / (2.0 * acceleration)))
        reference = self.reference.predict(target_time + speed / acceleration)
        s = self.settings
        wanted = rotation_from_quaternion(reference.orientation) if s.track_orientation else None

        def progress(pose: pin.SE3, jacobian: np.ndarray) -> float:
            rate = float((reference.position - pose.translation) @ (jacobian[:3] @ omega))
            if wanted is not None:
                turn = pin.log3(wanted @ pose.rotation.T)
                rate += s.orientation_weight ** 2 * float(turn @ (jacobian[3:] @ omega))
            return rate
        return (progress(pose, jacobian) > 0.0
                and progress(*self.model.tip_pose_and_jacobian(stop)) < 0.0)

    def _send(self, command: np.ndarray, q: np.ndarray) -> None:
        """The command as it is sent: within the rate limits, then the position limits."""
        rate = self.command_rate
        rate.limit(command)
        if rate.active:   # a joint position limit comes first (the limiter cannot see ahead)
            limits = self.model.limits
            low = np.minimum(0.0, (limits.lower - q) / self.period)
            high = np.maximum(0.0, (limits.upper - q) / self.period)
            if np.any(command < low) or np.any(command > high):
                np.clip(command, low, high, out=command)
                rate.command[:] = command

    def halt(self) -> np.ndarray:
        """The next command of a stop (stale joint states, shutdown): zero, or a ramp to it.

        With ``max_joint_jerk`` set the ramp keeps the rate limits; it is over when
        :attr:`command_rate`'s ``at_rest``, within its ``stop_time()``.
        """
        return self.command_rate.halt()

    # -- the tick -------------------------------------------------------------------------------

    def tick(self, t: float, q: np.ndarray, *, stamp: Optional[float] = None) -> TickResult:
        """One control period from measured joint angles ``q`` at time ``t`` [s].

        Args:
            t: now [s].
            q: the measured joint positions [rad].
            stamp: when ``q`` was measured [s]; None: unknown, taken as ``t``. A stamped
                measurement, with the commands sent before it, tells the loop's delay and lag
                (:mod:`.loop_response`; a stamp seen before is not taken again).

        Seeds itself from ``q`` on the first call. Returns a :class:`TickResult`.
        """
        q = np.array(q, dtype=float)   # our own (writeable) copy: the compiled steps take it
        stamped = stamp is not None
        stamp = float(stamp) if stamped else t
        if not self.seeded:
            self.seed(q, t)   # which sets the time and the last reference too
        s = self.settings
        limits = self.model.limits
        compensation = self.compensation
        planned = compensation.period   # what the last tick planned its command to be held for
        compensation.update(s.latency_compensation, s.loop_delay, s.drive_time_constant,
                            t - self.time, t - stamp)
        lead = compensation.lead
        # A tick that comes late (or early) on a busy machine: the arm kept the last velocity
        # command for the time that really passed, so the virtual trajectory does too (in
        # lock-step, elapsed == the period planned and this does nothing).
        extra = min(t - self.time, MAX_ELAPSED_PERIODS * self.dt) - planned
        if abs(extra) > ON_TIME_S and extra > -planned:
            self.theta = limits.clip(self.theta + self.omega * extra)
        compensation.record(t, self.theta)
        target_time = t + lead + self.period
        self.measured_joints = q
        encoder_steps(q, self._last_measured, self._encoder_step)
        self.reference.start_due(target_time)
        reference = self.hand_state_now(target_time)
        # r_n: the reference now. Normally last tick's target; after a late or early tick,
        # sampled afresh, so Δr splits into the motion still to come and the distance to close.
        previous = self._previous_reference
        if abs(t - self.time - planned) > ON_TIME_S:
            previous = self.hand_state_now(t + lead)
        pose, jacobian = self.model.tip_pose_and_jacobian(self.theta)
        compensation.update_sag(jacobian[:6 if s.track_orientation else 3], self.omega)
        ik, shortfall = self._ik_step(s, reference, pose, jacobian, previous)
        feedback_gain = s.joint_feedback_gain
        blend = self._blend_weight(t)
        if blend < 1.0:
            # Settings changed a moment ago: cross-fade the old step into the new one. Both
            # move the hand by (about) Δr, so any mix of them does too (J is linear).
            old, old_shortfall = self._ik_step(self._blend_from, reference, pose, jacobian,
                                               previous)
            ik.delta_theta = blend * ik.delta_theta + (1.0 - blend) * old.delta_theta
            shortfall = blend * shortfall + (1.0 - blend) * old_shortfall
            feedback_gain = (blend * feedback_gain
                             + (1.0 - blend) * self._blend_from.joint_feedback_gain)

        # Keep the virtual trajectory itself within the velocity and acceleration limits (each
        # scaled as a whole: the direction is kept); the command within the velocity limits, and
        # one period of it short of the position limits. ``residual``: how far the virtual hand
        # stays from the reference after this step (linear prediction); large and not
        # velocity-limited means out of reach or at a limit.
        n = self.model.dof
        omega = np.empty(n)
        theta_next = np.empty(n)
        command = np.empty(n)
        acceleration = s.max_joint_acceleration
        if self.collision_avoidance is not None and \
                self.collision_avoidance.releases_acceleration:
            acceleration = math.inf   # a collision ahead: stopping short comes first
        # The feedback compares q with where the virtual trajectory was when q was measured,
        # through each joint's offset from it, carried from tick to tick within what its
        # encoder allows (θ_seen: the rounding taken out); a joint at rest within an encoder
        # step of it is taken as there.
        measured_at, theta_seen = self._measured_at, self._theta_seen
        encoder_offsets(compensation.theta_at(stamp - lead, self.theta), q, self._encoder_step,
                        self._encoder_offset, theta_seen)
        rest_deadband(theta_seen, q, self.omega, self.period, self._encoder_step,
                      feedback_gain, measured_at)
        # What both calls of joint_motion share: all but the step.
        motion = (self.omega, self.theta, q, limits.lower, limits.upper, limits.velocity,
                  self.period, acceleration, feedback_gain, reference.position - pose.translation,
                  jacobian, measured_at, compensation.lag_gains(), omega, theta_next, command)
        scale, residual = joint_motion(ik.delta_theta, *motion)
        if residual > REACH_CHECK_M and (
                (reference.resting and not self._brings_closer(reference, pose, theta_next))
                or self._would_pass_closest(target_time, pose, jacobian, theta_next, omega,
                                            acceleration)):
            # Rest (brake) where it is: the velocity brought to zero within the acceleration
            # limit.
            speed = float(np.max(np.abs(self.omega)))
            keep = max(0.0, 1.0 - acceleration * self.period / speed) if speed > 0.0 else 0.0
            scale, residual = joint_motion(self.omega * (keep * self.period), *motion)
        self._send(command, q)
        self._far = residual > REACH_CHECK_M
        if stamped:
            compensation.response.observe(stamp, q)
        compensation.response.sent(t, command)

        self.theta = theta_next
        self.omega = omega
        self._previous_reference = reference
        if isinstance(self.reference.source, TwistJog):
            # Every tick: it also tells when a held jog's hand has caught up. (Called only past
            # the lead, as before the hold, a jog into a wall slid 7 mm off its line.)
            self.reference.source.restrain(pose.translation, JOG_LEAD_M)
        self.time = t
        return TickResult(command=command, theta=theta_next.copy(), omega=omega.copy(),
                          reference=reference, measured_joints=q, model=self.model,
                          reference_now=(previous.position if stamp == t and lead == 0.0
                                         else self.hand_state_now(stamp).position),
                          target_time=target_time, damping=ik.damping,
                          ik=ik, velocity_scale=scale,
                          locked_joints=ik.locked_joints, reference_residual=residual,
                          step_shortfall=shortfall)
