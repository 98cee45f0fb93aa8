"""Hand reference traj(t): timed waypoints and streamed targets (the note's r_n = traj(nΔt)).

Two sources of a hand reference, both sampled at the control rate:

* :class:`HandTrajectory` interpolates timed waypoints, C1 in position (cubic Hermite) and in
  orientation (cubic Hermite in the tangent space of each segment's first rotation; slerp with
  smoothstep timing when the knot velocities are zero). It starts from the reference state at
  the time it is received, so replacing one trajectory by another never makes the reference jump.
* :class:`PoseTargetFollower` approaches a streamed single target at bounded speed and
  acceleration, without overshoot, and holds it once there.

Conventions: positions [m] as (3,) arrays; orientations as unit quaternions in ROS order
``(x, y, z, w)``; linear velocity [m/s] and angular velocity [rad/s] as (3,) arrays, both
expressed in the base (world) frame; times [s] as floats. No ROS types: plain numpy.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
import math

import numpy as np

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.kernels.trajectory_sample import sample_segment

_POSE_MATCH_TOLERANCE = 1e-9   # [m] and [rad]: a first waypoint at time 0 must equal the start
_SMALL_ANGLE = 1e-6            # [rad]: below this, series expansions replace the exact formulas


# ---------------------------------------------------------------------------------------------
# Validation helpers


def _vector(value, name: str, shape: tuple) -> np.ndarray:
    """Return ``value`` as a new finite float array of ``shape``, or raise TrajectoryError.

    A ``None`` in ``shape`` accepts any length along that axis.
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise TrajectoryError(f'{name} must be numeric, got {value!r} ({error}).') from None
    if len(array.shape) != len(shape) or any(
            size is not None and size != actual for size, actual in zip(shape, array.shape)):
        wanted = '(' + ', '.join('N' if size is None else str(size) for size in shape) + (
            ',)' if len(shape) == 1 else ')')
        raise TrajectoryError(f'{name} must have shape {wanted}, got shape {array.shape}.')
    if not np.all(np.isfinite(array)):
        raise TrajectoryError(f'{name} must be finite, got {array.tolist()}.')
    return array


def _unit_quaternions(value, name: str, shape: tuple) -> np.ndarray:
    """Return quaternion(s) ``value`` (xyzw, last axis) normalised, or raise TrajectoryError."""
    array = _vector(value, name, shape)
    norms = np.linalg.norm(array, axis=-1, keepdims=True)
    if np.any(norms < 1e-12):
        raise TrajectoryError(f'{name} contains a zero quaternion, which is no rotation.')
    return array / norms


def _time(value, name: str) -> float:
    """Return ``value`` as a finite float, or raise TrajectoryError."""
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise TrajectoryError(f'{name} must be a number of seconds, got {value!r}.') from None
    if not math.isfinite(result):
        raise TrajectoryError(f'{name} must be finite, got {result}.')
    return result


def _positive(value, name: str) -> float:
    """Return ``value`` as a finite float > 0, or raise TrajectoryError."""
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise TrajectoryError(f'{name} must be a number, got {value!r}.') from None
    if not (math.isfinite(result) and result > 0.0):
        raise TrajectoryError(f'{name} must be finite and > 0, got {result}.')
    return result


# ---------------------------------------------------------------------------------------------
# Rotation helpers (quaternions xyzw; vectorised over leading axes where noted)


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the Hamilton product a ⊗ b of xyzw quaternions (vectorised over leading axes)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def _quat_multiply_one(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return a ⊗ b for two single xyzw quaternions (fast path for one sample)."""
    ax, ay, az, aw = a.tolist()
    bx, by, bz, bw = b.tolist()
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def _quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Return the conjugate (inverse, for unit q) of xyzw quaternions (vectorised)."""
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Return the rotation matrices (..., 3, 3) of unit xyzw quaternions (..., 4)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _quat_log(q: np.ndarray) -> np.ndarray:
    """Return the rotation vectors [rad] of unit xyzw quaternions, the short way (vectorised).

    q and -q give the same result; the angle is at most π.
    """
    q = np.where(q[..., 3:] < 0.0, -q, q)
    vector, w = q[..., :3], q[..., 3]
    sin_half = np.linalg.norm(vector, axis=-1)
    angle = 2.0 * np.arctan2(sin_half, w)
    small = sin_half < 1e-12
    factor = np.where(small, 2.0 / np.where(small, w, 1.0), angle / np.where(small, 1.0, sin_half))
    return factor[..., None] * vector


def _quat_log_one(q: np.ndarray) -> np.ndarray:
    """Return the rotation vector [rad] of one unit xyzw quaternion, the short way (angle ≤ π)."""
    x, y, z, w = q.tolist()
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    sin_half = math.sqrt(x * x + y * y + z * z)
    factor = 2.0 / w if sin_half < 1e-12 else 2.0 * math.atan2(sin_half, w) / sin_half
    return np.array([factor * x, factor * y, factor * z])


def _quat_exp(phi: np.ndarray) -> np.ndarray:
    """Return the unit xyzw quaternion of one rotation vector ``phi`` [rad], shape (3,)."""
    x, y, z = phi.tolist()
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < _SMALL_ANGLE:
        scale = 0.5 - angle * angle / 48.0
    else:
        scale = math.sin(0.5 * angle) / angle
    return np.array([scale * x, scale * y, scale * z, math.cos(0.5 * angle)])


def _jlog3_apply(phi: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return Jlog3(exp3(phi)) @ u, the inverse right Jacobian of SO(3), rows vectorised.

    Jr⁻¹(φ) = I + ½[φ]× + (1/θ² − cot(θ/2)/(2θ)) [φ]×², θ = |φ| ≤ π (the same as pin.Jlog3).
    """
    angle = np.linalg.norm(phi, axis=-1)
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    exact = 1.0 / safe ** 2 - 0.5 / (safe * np.tan(0.5 * safe))
    coefficient = np.where(small, 1.0 / 12.0 + angle ** 2 / 720.0, exact)
    cross = np.cross(phi, u)
    return u + 0.5 * cross + coefficient[..., None] * np.cross(phi, cross)


def _short_way_signs(quaternions: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Return ``quaternions`` (N, 4) with signs flipped so each is within 90° of the previous.

    The first is compared with ``reference``, so consecutive rotations take the short way.
    """
    previous = np.vstack([reference, quaternions[:-1]])
    dots = np.sum(previous * quaternions, axis=1)
    signs = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    return quaternions * signs[:, None]


def _three_point_slopes(slopes: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Return the interior knot rates from segment rates, the non-uniform finite-difference rule.

    For knot k between segments k-1 and k: (h_k s_(k-1) + h_(k-1) s_k) / (h_(k-1) + h_k), the
    derivative of the parabola through the three knots (exact for quadratic motion).
    """
    before, after = slopes[:-1], slopes[1:]
    h_before, h_after = durations[:-1, None], durations[1:, None]
    return (h_after * before + h_before * after) / (h_before + h_after)


# ---------------------------------------------------------------------------------------------


@dataclass(eq=False)
class HandState:
    """Pose and velocity of the hand (tip frame in the base frame).

    The constructor copies its inputs, checks shapes and finiteness and normalises the
    quaternion; bad values raise :class:`TrajectoryError`.

    Attributes:
        position: (3,) position [m].
        orientation: (4,) unit quaternion, xyzw (ROS order).
        linear_velocity: (3,) linear velocity [m/s], base frame.
        angular_velocity: (3,) angular velocity [rad/s], base frame.
    """

    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray

    def __post_init__(self):
        """Check and copy the fields."""
        self.position = _vector(self.position, 'position', (3,))
        self.orientation = _unit_quaternions(self.orientation, 'orientation', (4,))
        self.linear_velocity = _vector(self.linear_velocity, 'linear_velocity', (3,))
        self.angular_velocity = _vector(self.angular_velocity, 'angular_velocity', (3,))

    @classmethod
    def at_rest(cls, position, orientation) -> HandState:
        """Return the state at ``position`` [m] and ``orientation`` (xyzw) with zero velocity."""
        return cls(position, orientation, np.zeros(3), np.zeros(3))

    @classmethod
    def _trusted(cls, position, orientation, linear_velocity, angular_velocity) -> HandState:
        """Return a state from arrays known to be valid, skipping the checks (hot path)."""
        state = cls.__new__(cls)
        state.position = position
        state.orientation = orientation
        state.linear_velocity = linear_velocity
        state.angular_velocity = angular_velocity
        return state

    def copy(self) -> HandState:
        """Return an independent copy."""
        return HandState._trusted(self.position.copy(), self.orientation.copy(),
                                  self.linear_velocity.copy(), self.angular_velocity.copy())

    def rotation(self) -> np.ndarray:
        """Return the orientation as a 3x3 rotation matrix (base ← tip)."""
        return _quat_to_matrix(self.orientation)


class HandTrajectory:
    """traj(t): C1 cubic Hermite for position, C1 tangent-space Hermite for orientation.

    Knot 0 is ``start`` at ``start_time``; knots 1..N are the waypoints. Between knots i and
    i+1 (duration h, τ = (t − t_i)/h ∈ [0, 1]):

    * position: the cubic Hermite from p_i to p_(i+1) with tangents h·v_i and h·v_(i+1);
    * orientation: R(τ) = R_i · exp3(H(τ)), H the cubic Hermite in R³ from 0 to
      φ = log3(R_iᵀ R_(i+1)) with tangents h·R_iᵀω_i and h·Jlog3(φ)·R_(i+1)ᵀω_(i+1), so the
      angular velocity R(τ)·Jr(H)·dH/dt equals ω_i and ω_(i+1) exactly at the knots. With zero
      knot velocities this is slerp with smoothstep timing.

    Velocities not given are estimated: interior knots by the non-uniform three-point rule
    (h_k s_(k−1) + h_(k−1) s_k)/(h_(k−1) + h_k) over the neighbouring segment rates s (for
    rotations, the world-frame rates R_i φ_i / h_i), the last knot zero (the reference stops).

    Before ``start_time`` the reference is the start state; after ``end_time`` it holds the last
    pose at zero velocity. Sampling costs O(log N).
    """

    def __init__(self, start: HandState, start_time: float, times, positions, orientations=None,
                 *, linear_velocities=None, angular_velocities=None):
        """Build the trajectory; raise :class:`TrajectoryError` on any unusable input.

        Args:
            start: the reference state now (pose and velocity); the trajectory begins there, so
                replacing a trajectory by one started from its current sample is C1.
            start_time: absolute time [s] of ``start``.
            times: (N,) times [s] from ``start_time``, finite, strictly increasing, first > 0. A
                first time of exactly 0 is accepted only if that waypoint's pose equals
                ``start`` within 1e-9 (m, rad); it is then dropped.
            positions: (N, 3) waypoint positions [m].
            orientations: (N, 4) waypoint quaternions (xyzw, normalised here, either sign: each
                segment takes the short way), or None to keep the start orientation.
            linear_velocities: (N, 3) velocities [m/s] at the waypoints, or None to estimate.
            angular_velocities: (N, 3) angular velocities [rad/s] (base frame) at the
                waypoints, or None to estimate.
        """
        if not isinstance(start, HandState):
            raise TrajectoryError(f'start must be a HandState, got {type(start).__name__}.')
        self._start = start.copy()
        self._start_time = _time(start_time, 'start_time')
        times = _vector(times, 'times', (None,))
        count = len(times)
        if count == 0:
            raise TrajectoryError('a trajectory needs at least one waypoint.')
        positions = _vector(positions, 'positions', (count, 3))
        if orientations is None:
            orientations = np.tile(self._start.orientation, (count, 1))
        else:
            orientations = _unit_quaternions(orientations, 'orientations', (count, 4))
        if linear_velocities is not None:
            linear_velocities = _vector(linear_velocities, 'linear_velocities', (count, 3))
        if angular_velocities is not None:
            angular_velocities = _vector(angular_velocities, 'angular_velocities', (count, 3))

        if times[0] < 0.0:
            raise TrajectoryError(f'times must start after 0, got a first time of {times[0]}.')
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            index = int(np.argmax(steps <= 0.0)) + 1
            raise TrajectoryError(
                f'times must be strictly increasing, but times[{index}] = {times[index]} '
                f'follows {times[index - 1]}.')
        if times[0] == 0.0:
            self._check_first_point_is_start(positions[0], orientations[0])
            if count == 1:
                raise TrajectoryError('a trajectory needs a waypoint with a time > 0.')
            times, positions, orientations = times[1:], positions[1:], orientations[1:]
            if linear_velocities is not None:
                linear_velocities = linear_velocities[1:]
            if angular_velocities is not None:
                angular_velocities = angular_velocities[1:]

        relative = np.concatenate([[0.0], times])
        durations = np.diff(relative)
        # Per segment, rows = powers of τ (0..3), columns = position (3) then H (3).
        self._quaternions, self._rotations, rotation_coefficients = self._rotation_coefficients(
            orientations, angular_velocities, durations)
        self._coefficients = np.concatenate(
            [self._position_coefficients(positions, linear_velocities, durations),
             rotation_coefficients], axis=2)
        self._knot_times = (self._start_time + relative).tolist()
        self._durations = durations.tolist()
        self._end_time = self._knot_times[-1]
        self._end_state = HandState._trusted(positions[-1].copy(), self._quaternions[-1].copy(),
                                             np.zeros(3), np.zeros(3))

    def _check_first_point_is_start(self, position: np.ndarray, orientation: np.ndarray):
        """Raise TrajectoryError unless a waypoint at time 0 equals the start pose."""
        distance = float(np.linalg.norm(position - self._start.position))
        relative = _quat_multiply(_quat_conjugate(self._start.orientation), orientation)
        angle = float(np.linalg.norm(_quat_log(relative)))
        if distance > _POSE_MATCH_TOLERANCE or angle > _POSE_MATCH_TOLERANCE:
            raise TrajectoryError(
                f'a waypoint at time 0 must equal the start pose, but it is {distance:.3g} m '
                f'and {angle:.3g} rad away from it.')

    def _position_coefficients(self, positions, velocities, durations) -> np.ndarray:
        """Return the per-segment cubic coefficients of the position, (N, 4, 3)."""
        points = np.vstack([self._start.position, positions])
        if velocities is None:
            slopes = np.diff(points, axis=0) / durations[:, None]
            velocities = np.vstack([_three_point_slopes(slopes, durations), np.zeros(3)])
        knot_velocities = np.vstack([self._start.linear_velocity, velocities])
        h = durations[:, None]
        p0, p1 = points[:-1], points[1:]
        m0, m1 = h * knot_velocities[:-1], h * knot_velocities[1:]
        return np.stack(
            [p0, m0, 3.0 * (p1 - p0) - 2.0 * m0 - m1, 2.0 * (p0 - p1) + m0 + m1], axis=1)

    def _rotation_coefficients(self, orientations, velocities, durations) -> tuple:
        """Return the knot quaternions, rotations and per-segment cubic coefficients of H.

        Shapes (N+1, 4), (N+1, 3, 3) and (N, 4, 3).
        """
        start = self._start.orientation
        quaternions = np.vstack([start, _short_way_signs(orientations, start)])
        rotations = _quat_to_matrix(quaternions)
        phi = _quat_log(_quat_multiply(_quat_conjugate(quaternions[:-1]), quaternions[1:]))
        if velocities is None:
            rates = np.einsum('nij,nj->ni', rotations[:-1], phi) / durations[:, None]
            velocities = np.vstack([_three_point_slopes(rates, durations), np.zeros(3)])
        knot_velocities = np.vstack([self._start.angular_velocity, velocities])
        body_start = np.einsum('nji,nj->ni', rotations[:-1], knot_velocities[:-1])
        body_end = np.einsum('nji,nj->ni', rotations[1:], knot_velocities[1:])
        h = durations[:, None]
        m0 = h * body_start
        m1 = h * _jlog3_apply(phi, body_end)
        coefficients = np.stack(
            [np.zeros_like(phi), m0, 3.0 * phi - 2.0 * m0 - m1, -2.0 * phi + m0 + m1], axis=1)
        return quaternions, rotations, coefficients

    @property
    def start_time(self) -> float:
        """Absolute time [s] at which the trajectory leaves the start state."""
        return self._start_time

    @property
    def end_time(self) -> float:
        """Absolute time [s] of the last waypoint, after which the reference holds."""
        return self._end_time

    @property
    def duration(self) -> float:
        """Length of the trajectory [s], ``end_time - start_time``."""
        return self._end_time - self._start_time

    def contains(self, t: float) -> bool:
        """Return whether absolute time ``t`` [s] lies in [start_time, end_time]."""
        return self._start_time <= t <= self._end_time

    def finished(self, t: float) -> bool:
        """Return whether the trajectory is over at absolute time ``t`` [s] (t ≥ end_time)."""
        return t >= self._end_time

    def sample(self, t: float) -> HandState:
        """Return the reference state at absolute time ``t`` [s]. O(log N).

        Before ``start_time``: the start state; after ``end_time``: the last pose, at rest.
        """
        if t <= self._start_time:
            return self._start.copy()
        if t >= self._end_time:
            return self._end_state.copy()
        index = bisect.bisect_right(self._knot_times, t) - 1
        h = self._durations[index]
        out = np.empty(13)
        sample_segment(self._coefficients[index], (t - self._knot_times[index]) / h, h,
                       self._rotations[index], self._quaternions[index], out)
        return HandState._trusted(out[0:3], out[3:7], out[7:10], out[10:13])


class PoseTargetFollower:
    """A streamed single target, approached at bounded speed, without overshoot.

    The reference moves toward the target with |v| ≤ max_linear_speed and |Δv| ≤
    max_linear_acceleration·Δt per sample, slowing down to arrive without overshoot, and turns
    toward the target orientation (slerp, the short way) at no more than max_angular_speed; it
    holds the target once there. Before the first :meth:`set_target`, the target is the start
    pose.

    Each sample integrates one step of Δt (semi-implicit: p += v_new·Δt). The speed toward the
    target is capped by the braking speed s_b with s_b·Δt + s_b²/(2a) = d (d the distance), so
    the reference can always stop in time, whatever the next Δt: moving straight at the target
    (from rest, or along the line), the distance never increases and the target is never passed.
    Velocity across the line (after a retarget, or a moving start) decays with the acceleration
    left after braking. The reference snaps onto the target once d ≤ a·Δt²/2 and |v| ≤ a·Δt.
    Lowering max_linear_speed below the current speed brakes at the acceleration limit.
    """

    def __init__(self, start: HandState, start_time: float, *, max_linear_speed: float,
                 max_linear_acceleration: float = 2.0, max_angular_speed: float = 1.0):
        """Start the follower at ``start`` (pose and velocity) at absolute time ``start_time``.

        Args:
            start: the reference state now; the follower continues from it without a jump.
            start_time: absolute time [s] of ``start``.
            max_linear_speed: largest speed [m/s], > 0.
            max_linear_acceleration: largest change of velocity per second [m/s²], > 0.
            max_angular_speed: largest angular speed [rad/s], > 0.
        """
        if not isinstance(start, HandState):
            raise TrajectoryError(f'start must be a HandState, got {type(start).__name__}.')
        self._time = _time(start_time, 'start_time')
        self._state = start.copy()
        self._target_position = start.position.copy()
        self._target_orientation = start.orientation.copy()
        self._max_speed = _positive(max_linear_speed, 'max_linear_speed')
        self._max_acceleration = _positive(max_linear_acceleration, 'max_linear_acceleration')
        self._max_angular_speed = _positive(max_angular_speed, 'max_angular_speed')

    @property
    def time(self) -> float:
        """The time of the last sample [s] (samples may not go back before it)."""
        return self._time

    @property
    def target_position(self) -> np.ndarray:
        """Copy of the target position [m]."""
        return self._target_position.copy()

    @property
    def target_orientation(self) -> np.ndarray:
        """Copy of the target orientation (xyzw)."""
        return self._target_orientation.copy()

    @property
    def max_linear_speed(self) -> float:
        """Largest speed [m/s]."""
        return self._max_speed

    @property
    def max_linear_acceleration(self) -> float:
        """Largest acceleration [m/s²]."""
        return self._max_acceleration

    @property
    def max_angular_speed(self) -> float:
        """Largest angular speed [rad/s]."""
        return self._max_angular_speed

    def set_target(self, position, orientation=None) -> None:
        """Aim at ``position`` [m] and ``orientation`` (xyzw; None keeps the orientation target).

        The reference continues from its current state, so its velocity does not jump.
        """
        position = _vector(position, 'target position', (3,))
        if orientation is not None:
            self._target_orientation = _unit_quaternions(orientation, 'target orientation', (4,))
        self._target_position = position

    def set_limits(self, *, max_linear_speed=None, max_linear_acceleration=None,
                   max_angular_speed=None) -> None:
        """Change the limits given (each > 0, same units as the constructor); None keeps one.

        All values are checked before any is changed.
        """
        speed = self._max_speed if max_linear_speed is None else _positive(
            max_linear_speed, 'max_linear_speed')
        acceleration = self._max_acceleration if max_linear_acceleration is None else _positive(
            max_linear_acceleration, 'max_linear_acceleration')
        angular = self._max_angular_speed if max_angular_speed is None else _positive(
            max_angular_speed, 'max_angular_speed')
        self._max_speed, self._max_acceleration, self._max_angular_speed = (
            speed, acceleration, angular)

    def reached(self, *, tolerance: float = 1e-6) -> bool:
        """Return whether the last sample is at the target and at rest.

        Args:
            tolerance: bound on the distance [m], the angle [rad] and the speeds [m/s, rad/s].
        """
        state = self._state
        distance = float(np.linalg.norm(self._target_position - state.position))
        relative = _quat_multiply(_quat_conjugate(state.orientation), self._target_orientation)
        angle = float(np.linalg.norm(_quat_log(relative)))
        return (distance <= tolerance and angle <= tolerance
                and float(np.linalg.norm(state.linear_velocity)) <= tolerance
                and float(np.linalg.norm(state.angular_velocity)) <= tolerance)

    def sample(self, t: float) -> HandState:
        """Advance from the last sampled time to absolute time ``t`` [s] and return the state.

        ``t`` must not decrease (TrajectoryError otherwise); the same ``t`` returns the same
        state.
        """
        t = _time(t, 't')
        dt = t - self._time
        if dt < 0.0:
            raise TrajectoryError(
                f'follower time must not decrease, got t = {t} after t = {self._time}.')
        if dt > 0.0:
            position, linear_velocity = self._step_position(dt)
            orientation, angular_velocity = self._step_orientation(dt)
            self._state = HandState._trusted(position, orientation, linear_velocity,
                                             angular_velocity)
            self._time = t
        return self._state.copy()

    def _step_position(self, dt: float) -> tuple:
        """Return the position [m] and velocity [m/s] after one step of ``dt`` [s]."""
        position, velocity = self._state.position, self._state.linear_velocity
        acceleration, budget = self._max_acceleration, self._max_acceleration * dt
        error = self._target_position - position
        distance = float(np.linalg.norm(error))
        if distance <= 0.5 * acceleration * dt * dt and np.linalg.norm(velocity) <= budget:
            return self._target_position.copy(), np.zeros(3)
        direction = error / distance if distance > 0.0 else np.zeros(3)
        along = float(direction @ velocity)
        braking = 2.0 * distance / (dt + math.sqrt(dt * dt + 2.0 * distance / acceleration))
        desired = min(self._max_speed, braking)
        if desired >= along:
            # Speed up (or turn): the step toward the desired velocity, clipped to the budget,
            # stays inside the speed ball (convexity) and never exceeds the braking speed.
            change = desired * direction - velocity
            size = float(np.linalg.norm(change))
            if size > budget:
                change *= budget / size
            new_velocity = velocity + change
        else:
            # Brake: the speed along the line first, then the rest of the budget on the
            # velocity across the line, so both only shrink.
            new_along = max(desired, along - budget)
            across = velocity - along * direction
            across_size = float(np.linalg.norm(across))
            left = math.sqrt(max(budget * budget - (along - new_along) ** 2, 0.0))
            if across_size > 0.0:
                across = across * max(0.0, 1.0 - left / across_size)
            new_velocity = new_along * direction + across
        return position + new_velocity * dt, new_velocity

    def _step_orientation(self, dt: float) -> tuple:
        """Return the orientation (xyzw) and angular velocity [rad/s] after a step of ``dt``."""
        orientation = self._state.orientation
        # The error as a rotation vector in the base frame: target = exp(error) ⊗ orientation.
        error = _quat_log_one(_quat_multiply_one(self._target_orientation,
                                                 _quat_conjugate(orientation)))
        angle = float(np.linalg.norm(error))
        largest = self._max_angular_speed * dt
        if angle <= largest:
            turn = error
            new_orientation = self._target_orientation.copy()
            if float(new_orientation @ orientation) < 0.0:
                new_orientation = -new_orientation   # keep the quaternion sign continuous
        else:
            turn = error * (largest / angle)
            new_orientation = _quat_multiply_one(_quat_exp(turn), orientation)
            new_orientation /= np.linalg.norm(new_orientation)
        angular_velocity = turn / dt
        return new_orientation, angular_velocity
