"""Timed hand waypoints as a smooth curve traj(t) (the note's r_n = traj(nΔt)).

:class:`HandTrajectory` interpolates timed waypoints, C1 in position (cubic Hermite) and in
orientation (cubic Hermite in the tangent space of each segment's first rotation; slerp with
smoothstep timing when the knot velocities are zero). It starts from the reference state at the
time it is received, so replacing one trajectory by another never makes the reference jump.
:class:`HandState` is a pose with its velocity, the sample of any hand reference.

Conventions: positions [m] as (3,) arrays; orientations as unit quaternions in ROS order
``(x, y, z, w)``; linear velocity [m/s] and angular velocity [rad/s] as (3,) arrays, both
expressed in the base (world) frame; times [s] as floats. No ROS types: plain numpy.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.kernels.trajectory_sample import sample_segment
from trajectory_ik.core.rotations import angle_between
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.core.values import finite_array
from trajectory_ik.core.values import finite_time
from trajectory_ik.core.values import unit_quaternions

_POSE_MATCH_TOLERANCE = 1e-9   # [m] and [rad]: a first waypoint at time 0 must equal the start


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
        self.position = finite_array(self.position, 'position', (3,))
        self.orientation = unit_quaternions(self.orientation, 'orientation', (4,))
        self.linear_velocity = finite_array(self.linear_velocity, 'linear_velocity', (3,))
        self.angular_velocity = finite_array(self.angular_velocity, 'angular_velocity', (3,))

    @classmethod
    def at_rest(cls, position, orientation) -> HandState:
        """Return the state at ``position`` [m] and ``orientation`` (xyzw) with zero velocity."""
        return cls(position, orientation, np.zeros(3), np.zeros(3))

    @property
    def resting(self) -> bool:
        """Whether it does not move (no linear or angular velocity)."""
        return not (np.any(self.linear_velocity) or np.any(self.angular_velocity))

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
        return rotation_from_quaternion(self.orientation)

    def distance_to(self, position, orientation=None) -> tuple:
        """``(metres, radians)`` from this pose to ``position`` and ``orientation`` (None: 0)."""
        angle = 0.0 if orientation is None else angle_between(self.orientation, orientation)
        return float(np.linalg.norm(position - self.position)), angle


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
        self._start_time = finite_time(start_time, 'start_time')
        times = finite_array(times, 'times', (None,))
        count = len(times)
        if count == 0:
            raise TrajectoryError('a trajectory needs at least one waypoint.')
        positions = finite_array(positions, 'positions', (count, 3))
        if orientations is None:
            orientations = np.tile(self._start.orientation, (count, 1))
        else:
            orientations = unit_quaternions(orientations, 'orientations', (count, 4))
        if linear_velocities is not None:
            linear_velocities = finite_array(linear_velocities, 'linear_velocities', (count, 3))
        if angular_velocities is not None:
            angular_velocities = finite_array(angular_velocities, 'angular_velocities', (count, 3))

        if times[0] < 0.0:
            raise TrajectoryError(f'times must start after 0, got a first time of {times[0]}.')
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            index = int(np.argmax(steps <= 0.0)) + 1
            raise TrajectoryError(
                f'times must be strictly increasing, but times[{index}] = {times[index]} '
                f'follows {times[index - 1]}.')
        if times[0] == 0.0:
            distance, angle = self._start.distance_to(positions[0], orientations[0])
            if distance > _POSE_MATCH_TOLERANCE or angle > _POSE_MATCH_TOLERANCE:
                raise TrajectoryError(
                    f'a waypoint at time 0 must equal the start pose, but it is {distance:.3g} '
                    f'm and {angle:.3g} rad away from it.')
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
        rotations = np.array([rotation_from_quaternion(q) for q in quaternions])
        phi = np.array([pin.log3(a.T @ b) for a, b in zip(rotations[:-1], rotations[1:])])
        if velocities is None:
            rates = np.einsum('nij,nj->ni', rotations[:-1], phi) / durations[:, None]
            velocities = np.vstack([_three_point_slopes(rates, durations), np.zeros(3)])
        knot_velocities = np.vstack([self._start.angular_velocity, velocities])
        body_start = np.einsum('nji,nj->ni', rotations[:-1], knot_velocities[:-1])
        body_end = np.einsum('nji,nj->ni', rotations[1:], knot_velocities[1:])
        h = durations[:, None]
        m0 = h * body_start
        m1 = h * np.array([pin.Jlog3(pin.exp3(v)) @ w for v, w in zip(phi, body_end)])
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
