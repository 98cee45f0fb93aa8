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

No ROS here: the node feeds it measurements and times and publishes what it returns.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import math
from typing import Optional

import numpy as np
import pinocchio as pin

from trajectory_ik.core.differential_ik import DampingMode
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import IKStep
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.kernels.tick import hand_displacement
from trajectory_ik.core.kernels.tick import joint_motion
from trajectory_ik.core.kernels.tick import step_bounds
from trajectory_ik.core.kernels.tick import step_shortfall
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.trajectory import HandState
from trajectory_ik.core.trajectory import HandTrajectory
from trajectory_ik.core.trajectory import PoseTargetFollower


_IDENTITY = np.eye(3)   # shared and read-only: "no orientation offset"
_IDENTITY.flags.writeable = False


def _norm(vector: np.ndarray) -> float:
    """|v| of a 1-D float array: what np.linalg.norm computes (√(v·v)), without its wrapper."""
    return math.sqrt(vector.dot(vector))


# Past this many periods since the last tick the arm is taken to have stopped (the node
# commands zero when joint states go stale; the simulator holds after command_timeout).
MAX_ELAPSED_PERIODS = 20.0


def _clamp_norm(vector: np.ndarray, largest: float) -> None:
    """Scale ``vector`` in place down to norm ``largest`` if it is longer."""
    norm = _norm(vector)
    if norm > largest:
        vector *= largest / norm


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    return np.asarray(pin.Quaternion(rotation).normalized().coeffs(), dtype=float)


@dataclass
class ControllerSettings:
    """Run-time settings of :class:`TrackingController` (the node's dynamic parameters).

    Attributes:
        epsilon: ε of §4 (≥ 0).
        damping: 'constant', 'manipulability' or 'singular_value'.
        damping_threshold: w₀ / σ₀ of the adaptive damping modes (> 0).
        joint_weights: W_ii of §6, per joint (> 0); None = all 1.
        rest_pose: θ_normal of §5 [rad]; None = the first measured pose.
        pullback_gain: k_pb [1/s] (≥ 0).
        model_correction: True: Δr against f(θ_n) (no drift); False: the note's r_{n+1} − r_n.
        joint_feedback_gain: K_q [1/s] (≥ 0), pulls the measured arm onto θ_n.
        track_orientation: also track the hand orientation (6 task rows).
        max_linear_speed, max_linear_acceleration, max_angular_speed: limits for streamed
            target poses [m/s, m/s², rad/s].
        settings_blend_time: new settings are cross-faded in over this time [s], so the
            command never jumps when they change (0: at once).
        orientation_weight: weight [m/rad] of the orientation rows against the position rows
            when ``track_orientation`` is on; below 1 favours position where both cannot be
            met (it changes nothing where they can, without damping).
        correction_gain: the share (0–1] of the virtual hand's distance to the reference
            closed each tick, on top of the reference's own motion (1: dead-beat).
        max_joint_acceleration: largest change of the target joint velocities [rad/s²]
            (URDFs carry no acceleration limits): no command spikes, whatever the input.
        max_hand_speed, max_hand_angular_speed: Δr is clamped to these times Δt [m/s,
            rad/s]: a far reference is approached in small, well-linearised steps.
        max_hand_acceleration: a far reference is approached at a speed the hand can brake
            from at this deceleration [m/s²] (no overshoot).
    """

    epsilon: float = 0.02
    damping: str = 'constant'
    damping_threshold: float = 0.01
    joint_weights: Optional[np.ndarray] = None
    rest_pose: Optional[np.ndarray] = None
    pullback_gain: float = 1.0
    model_correction: bool = True
    joint_feedback_gain: float = 10.0
    track_orientation: bool = False
    max_linear_speed: float = 0.25
    max_linear_acceleration: float = 2.0
    max_angular_speed: float = 1.0
    settings_blend_time: float = 0.25
    max_hand_speed: float = 1.5
    orientation_weight: float = 1.0
    correction_gain: float = 0.5
    max_hand_acceleration: float = 5.0
    max_joint_acceleration: float = 20.0
    max_hand_angular_speed: float = 3.0


@dataclass
class TickResult:
    """What one tick produced.

    Attributes:
        command: ω to send [rad/s], command order; finite, within limits.
        theta: θ_{n+1}, the new target joint angles [rad].
        omega: (θ_{n+1} − θ_n)/Δt, the target joint velocities [rad/s].
        reference: the hand reference r_{n+1} (a HandState).
        measured_joints: q_n, the measured joint angles the tick started from [rad].
        measured_pose: hand pose f(q_n) from the measured joints (pin.SE3; computed on
            first read).
        tracking_error: |r_n − f(q_n)| [m], reference vs measured hand position (likewise).
        damping: λ used; smallest_singular_value, manipulability: of the weighted Jacobian.
        velocity_scale: factor (≤ 1) applied to keep within velocity limits.
        locked_joints: joints held at a position limit this tick.
        reference_residual: |r_{n+1} − f(θ_{n+1})| predicted to first order [m]: how far
            the virtual hand stays from the reference (out of reach, at a limit).
        step_shortfall: the part (0–1) of this tick's wanted hand step Δr the IK step itself
            cannot make, before speed limits: near 1 at the edge of the workspace.
    """

    command: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    reference: HandState
    measured_joints: np.ndarray
    damping: float
    ik: IKStep = field(repr=False)
    velocity_scale: float = 1.0
    locked_joints: list = field(default_factory=list)
    reference_residual: float = 0.0
    step_shortfall: float = 0.0
    # What measured_pose and tracking_error are computed from: the model and r_n's position.
    model: Optional[RobotModel] = field(default=None, repr=False, compare=False)
    reference_now: Optional[np.ndarray] = field(default=None, repr=False, compare=False)

    @property
    def measured_pose(self) -> pin.SE3:
        """Hand pose f(q_n) from the measured joints (forward kinematics on first read)."""
        pose = self.__dict__.get('_measured_pose')
        if pose is None:
            # Only when asked: a node publishes it a few times a second, not every tick.
            pose = self.__dict__['_measured_pose'] = self.model.forward_kinematics(
                self.measured_joints)
        return pose

    @property
    def tracking_error(self) -> float:
        """|r_n − f(q_n)| [m]: the reference now vs the measured hand position."""
        return _norm(self.reference_now - self.measured_pose.translation)

    @property
    def smallest_singular_value(self) -> float:
        """σ_min of the weighted Jacobian (an SVD, computed on first read)."""
        return self.ik.smallest_singular_value

    @property
    def manipulability(self) -> float:
        """Manipulability of the weighted Jacobian (computed on first read)."""
        return self.ik.manipulability


class TrackingController:
    """Differential-IK tracking of a hand reference (see the module docstring).

    Args:
        model: the :class:`RobotModel` of the arm.
        control_period: Δt [s].
        settings: initial :class:`ControllerSettings`.
        collision_avoidance: an optional
            :class:`~trajectory_ik.core.collision_avoidance.CollisionAvoidance`, consulted
            right after each IK step (None: no collision avoidance).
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
        self.theta: Optional[np.ndarray] = None   # θ_n; None until seeded
        self.omega = np.zeros(model.dof)
        self.reference_source = None              # HandTrajectory or PoseTargetFollower
        self._pending = None                      # (start_time, builder) of a future trajectory
        self._previous_reference: Optional[HandState] = None
        # Rotation applied to the reference orientation (world frame): set when orientation
        # tracking is switched on, so it starts from the hand's present orientation.
        self._orientation_offset = _IDENTITY
        self._blend_from: Optional[ControllerSettings] = None   # settings being faded out
        self._blend_start = 0.0
        self.time: Optional[float] = None         # time of the last tick [s]

    # -- state ----------------------------------------------------------------------------------

    @property
    def seeded(self) -> bool:
        """Whether θ_n has been seeded from a measurement."""
        return self.theta is not None

    def seed(self, q: np.ndarray, t: float) -> None:
        """Start the virtual trajectory at the measured angles ``q`` and hold the hand there."""
        self.theta = self.model.limits.clip(np.array(q, dtype=float))
        self.omega = np.zeros(self.model.dof)
        if self.settings.rest_pose is None:
            self.settings = replace(self.settings, rest_pose=self.theta.copy())
        self.hold(t)

    def reference_moving(self, t: float) -> bool:
        """Whether the reference still moves at ``t`` (or a trajectory waits to start)."""
        source = self.reference_source
        if self._pending is not None:
            return True
        if isinstance(source, PoseTargetFollower):
            return not source.reached()
        return source is not None and not source.finished(t)

    def hand_state_now(self, t: float) -> HandState:
        """The reference at time ``t``, or the virtual hand at rest when there is none."""
        source = self.reference_source
        if source is not None:
            if isinstance(source, PoseTargetFollower):
                t = max(t, source.time)   # a follower integrates forward only
            return self._with_offset(source.sample(t))
        pose = self.model.forward_kinematics(self.theta)
        return HandState.at_rest(pose.translation.copy(),
                                 quaternion_from_rotation(pose.rotation))

    def _with_offset(self, state: HandState) -> HandState:
        if self._orientation_offset is _IDENTITY:
            return state
        rotation = self._orientation_offset @ state.rotation()
        return HandState(state.position, quaternion_from_rotation(rotation),
                         state.linear_velocity, self._orientation_offset @ state.angular_velocity)

    def _install(self, source) -> None:
        """Make ``source`` the reference (it was built from the effective reference)."""
        self.reference_source = source
        self._orientation_offset = _IDENTITY

    def hold(self, t: float) -> None:
        """Stop where the virtual hand is now: the reference becomes a fixed pose."""
        pose = self.model.forward_kinematics(self.theta)
        rest = HandState.at_rest(pose.translation.copy(), quaternion_from_rotation(pose.rotation))
        self._install(HandTrajectory(rest, t, [self.dt], rest.position[None, :],
                                     rest.orientation[None, :]))
        self._pending = None
        self._previous_reference = rest
        self.time = t

    def update_settings(self, settings: ControllerSettings) -> None:
        """Apply new settings (call between ticks)."""
        if self.seeded and settings.rest_pose is None:
            settings = replace(settings, rest_pose=self.settings.rest_pose)
        if isinstance(self.reference_source, PoseTargetFollower):
            self.reference_source.set_limits(
                max_linear_speed=settings.max_linear_speed,
                max_linear_acceleration=settings.max_linear_acceleration,
                max_angular_speed=settings.max_angular_speed)
        if settings.track_orientation and not self.settings.track_orientation and self.seeded:
            # Start orientation tracking from where the hand points now, not from whatever
            # orientation the (position-only) reference happened to carry.
            hand = self.model.forward_kinematics(self.theta).rotation
            reference = (self._previous_reference or self.hand_state_now(self.time)).rotation()
            raw = self._orientation_offset.T @ reference
            offset = hand @ raw.T
            self._orientation_offset = _IDENTITY if np.array_equal(offset, _IDENTITY) else offset
        if self.seeded and self.time is not None and settings.settings_blend_time > 0.0:
            # Fade from what is in force now (itself perhaps a mix: restart from the new end).
            self._blend_from = self.settings
            self._blend_start = self.time
        self.settings = settings

    # -- references -----------------------------------------------------------------------------

    def set_trajectory(self, start_time: float, times, positions, orientations=None, *,
                       linear_velocities=None, angular_velocities=None) -> float:
        """Replace the reference with timed waypoints (times relative to ``start_time``).

        The new trajectory begins from the reference's own state at ``start_time`` (pose and
        velocity), so the switch is smooth. A start in the past starts now (with the same
        relative times). Returns the start time used. Raises
        :class:`trajectory.TrajectoryError` on bad waypoints.
        """
        now = self.time if self.time is not None else start_time
        start = max(float(start_time), now)

        def build(at: float, state: HandState):
            return HandTrajectory(state, at, times, positions, orientations,
                                  linear_velocities=linear_velocities,
                                  angular_velocities=angular_velocities)

        # Validate now (against the present reference) so the caller hears of errors at once.
        build(start, self.hand_state_now(now) if self.seeded else HandState.at_rest(
            np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])))
        if start <= now + 1e-12 and self.seeded:
            self._install(build(start, self.hand_state_now(start)))
            self._pending = None
        else:
            self._pending = (start, build)
        return start

    def prepare_trajectory(self, start_time: float, times, positions, orientations=None, *,
                           linear_velocities=None,
                           angular_velocities=None) -> Optional[HandTrajectory]:
        """Build ahead of time the trajectory :meth:`set_trajectory` would start.

        Returns None if the present reference cannot be sampled ahead (a streamed target).
        Safe to call from another thread while ticks go on; hand the result to
        :meth:`install_trajectory`.
        """
        if not self.seeded or not isinstance(self.reference_source, HandTrajectory):
            return None
        state = self.hand_state_now(start_time)
        return HandTrajectory(state, start_time, times, positions, orientations,
                              linear_velocities=linear_velocities,
                              angular_velocities=angular_velocities)

    def install_trajectory(self, start_time: float, trajectory: HandTrajectory) -> None:
        """Switch to a trajectory from :meth:`prepare_trajectory` at ``start_time``.

        If the switch time has passed already, it switches now: both curves share pose and
        velocity at ``start_time``, so the step is only second order in the delay.
        """
        if self.time is not None and start_time <= self.time + 1e-12:
            self._install(trajectory)
            self._pending = None
        else:
            self._pending = (start_time, lambda at, state: trajectory)

    def set_target_pose(self, t: float, position: np.ndarray,
                        orientation: Optional[np.ndarray] = None) -> None:
        """Stream a single target pose, approached at the configured speed limits."""
        offset = self._orientation_offset is not _IDENTITY
        if offset or not isinstance(self.reference_source, PoseTargetFollower):
            self._install(PoseTargetFollower(
                self.hand_state_now(t), t,
                max_linear_speed=self.settings.max_linear_speed,
                max_linear_acceleration=self.settings.max_linear_acceleration,
                max_angular_speed=self.settings.max_angular_speed))
        self._pending = None
        self.reference_source.set_target(position, orientation)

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
        # step stays small. Only a share of the distance is closed per tick (correction_gain;
        # 1 is dead-beat): a command held for k periods by a late tick multiplies it by k, and
        # the loop stays stable while k·gain < 2.
        hand_displacement(reference.position, previous.position, pose.translation, self.dt,
                          s.max_hand_speed, s.model_correction, s.correction_gain,
                          s.max_hand_acceleration, delta_r)
        if rows == 6:
            delta_r[3:] = pin.log3(reference.rotation() @ previous.rotation().T)
            if s.model_correction:
                delta_r[3:] += s.correction_gain * pin.log3(previous.rotation()
                                                            @ pose.rotation.T)
            _clamp_norm(delta_r[3:], s.max_hand_angular_speed * self.dt)
        task_jacobian = jacobian[:rows]
        if rows == 6 and s.orientation_weight != 1.0:
            # Metres and radians in one least-squares task: the weight [m/rad] sets the trade
            # when both cannot be had (an arm with fewer than six joints, near a singularity).
            task_jacobian = task_jacobian.copy()
            task_jacobian[3:] *= s.orientation_weight
            delta_r[3:] *= s.orientation_weight
        lower, upper = self._step_bounds(s)
        ik_settings = IKSettings(
            epsilon=s.epsilon, damping=DampingMode(s.damping),
            damping_threshold=s.damping_threshold, joint_weights=s.joint_weights,
            rest_pose=s.rest_pose, pullback_gain=s.pullback_gain)
        ik = solve_step(task_jacobian, delta_r, self.theta, self.dt, ik_settings,
                        lower=lower, upper=upper)
        if self.collision_avoidance is not None:
            # No pair near: the same step object back. Else a step no closer than allowed.
            ik = self.collision_avoidance.constrain(
                ik, task_jacobian, delta_r, self.theta, self.dt, ik_settings, lower, upper,
                self.omega, s.max_joint_acceleration)
        return ik, step_shortfall(delta_r, jacobian, ik.delta_theta)

    def _step_bounds(self, s: ControllerSettings) -> tuple:
        """Return how far each joint may go this tick, as (lower, upper) positions.

        To its limit, but slowly enough near it to brake at the acceleration limit
        (v ≤ √(2 a d)); joints that would go further are locked and the others take over.
        """
        limits = self.model.limits
        lower = np.empty(self.model.dof)
        upper = np.empty(self.model.dof)
        step_bounds(self.theta, limits.lower, limits.upper, s.max_joint_acceleration, self.dt,
                    lower, upper)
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

    # -- the tick -------------------------------------------------------------------------------

    def tick(self, t: float, q: np.ndarray) -> TickResult:
        """One control period from measured joint angles ``q`` at time ``t`` [s].

        Seeds itself from ``q`` on the first call. Returns a :class:`TickResult`.
        """
        q = np.array(q, dtype=float)   # our own (writeable) copy: the compiled steps take it
        if not self.seeded:
            self.seed(q, t)
        s = self.settings
        limits = self.model.limits
        if self.time is not None:
            # A tick that comes late (or early) on a busy machine: the arm kept the last
            # velocity command for the time that really passed, so the virtual trajectory
            # does too (in lock-step, elapsed == Δt and this does nothing).
            extra = min(t - self.time, MAX_ELAPSED_PERIODS * self.dt) - self.dt
            if extra != 0.0 and extra > -self.dt:
                self.theta = limits.clip(self.theta + self.omega * extra)
        target_time = t + self.dt
        if self._pending is not None and target_time >= self._pending[0]:
            start, build = self._pending
            self._install(build(start, self.hand_state_now(start)))
            self._pending = None
        reference = self.hand_state_now(target_time)
        # r_n: the reference now. Normally last tick's target; after a late or early tick,
        # sampled afresh, so Δr splits into the motion still to come and the distance to close.
        previous = self._previous_reference
        if previous is None or self.time is None or abs(t - self.time - self.dt) > 1e-9:
            previous = self.hand_state_now(t)
        pose, jacobian = self.model.tip_pose_and_jacobian(self.theta)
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
        scale, residual = joint_motion(
            ik.delta_theta, self.omega, self.theta, q, limits.lower, limits.upper,
            limits.velocity, self.dt, acceleration, feedback_gain,
            reference.position - pose.translation, jacobian, omega, theta_next, command)

        self.theta = theta_next
        self.omega = omega
        self._previous_reference = reference
        self.time = t
        return TickResult(command=command, theta=theta_next.copy(), omega=omega.copy(),
                          reference=reference, measured_joints=q, model=self.model,
                          reference_now=previous.position, damping=ik.damping,
                          ik=ik, velocity_scale=scale,
                          locked_joints=ik.locked_joints, reference_residual=residual,
                          step_shortfall=shortfall)
