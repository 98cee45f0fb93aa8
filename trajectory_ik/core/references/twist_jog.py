"""Jogging: a hand reference that moves at a commanded twist, and stops smoothly without one.

:class:`TwistJog` is the hand reference behind ``~/target_twist``. Each sample integrates one
step toward the newest commanded twist (linear [m/s] and angular [rad/s], base frame), its
change bounded by the acceleration limits and its size by the speed limits; a twist older than
``timeout`` counts as zero, so the hand brakes to a stop at the acceleration limit. Position
and orientation are integrated semi-implicitly (p += v·Δt, R = exp(ω Δt)·R), so a pure
angular twist turns the hand about its own origin and leaves the position exactly in place.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.core.rotations import rotation_of_vector
from trajectory_ik.core.values import finite_array
from trajectory_ik.core.values import finite_time
from trajectory_ik.core.values import positive_number
from trajectory_ik.core.values import time_step


def _toward(velocity: np.ndarray, wanted: np.ndarray, largest_change: float,
            largest_size: float) -> np.ndarray:
    """``velocity`` moved toward ``wanted`` by at most ``largest_change``, capped in size."""
    if float(np.linalg.norm(wanted)) > largest_size:
        wanted = wanted * (largest_size / float(np.linalg.norm(wanted)))
    change = wanted - velocity
    size = float(np.linalg.norm(change))
    if size > largest_change:
        change *= largest_change / size
    return velocity + change


class TwistJog:
    """A reference moving at the commanded twist, within speed and acceleration limits.

    Args:
        start: the reference now; the jog continues from its pose and velocity.
        start_time: absolute time of ``start`` [s].
        max_linear_speed, max_angular_speed: speed limits [m/s, rad/s], > 0.
        max_linear_acceleration, max_angular_acceleration: [m/s², rad/s²], > 0.
        timeout: a twist older than this counts as zero [s], > 0.
    """

    def __init__(self, start: HandState, start_time: float, *, max_linear_speed: float,
                 max_angular_speed: float, max_linear_acceleration: float,
                 max_angular_acceleration: float, timeout: float):
        if not isinstance(start, HandState):
            raise TrajectoryError(f'start must be a HandState, got {type(start).__name__}.')
        self._time = finite_time(start_time, 'start_time')
        self._state = start.copy()
        self._linear = np.zeros(3)
        self._angular = np.zeros(3)
        self._commanded_at = -math.inf
        self.set_limits(max_linear_speed=max_linear_speed, max_angular_speed=max_angular_speed,
                        max_linear_acceleration=max_linear_acceleration,
                        max_angular_acceleration=max_angular_acceleration, timeout=timeout)

    @property
    def time(self) -> float:
        """The time of the last sample [s] (samples may not go back before it)."""
        return self._time

    def set_limits(self, *, max_linear_speed: float, max_angular_speed: float,
                   max_linear_acceleration: float, max_angular_acceleration: float,
                   timeout: float) -> None:
        """Change every limit at once (each > 0, units as for the constructor)."""
        limits = [positive_number(value, name) for value, name in (
            (max_linear_speed, 'max_linear_speed'), (max_angular_speed, 'max_angular_speed'),
            (max_linear_acceleration, 'max_linear_acceleration'),
            (max_angular_acceleration, 'max_angular_acceleration'), (timeout, 'timeout'))]
        (self._max_speed, self._max_angular_speed, self._max_acceleration,
         self._max_angular_acceleration, self._timeout) = limits

    def set_twist(self, t: float, linear, angular) -> None:
        """Command a twist (base frame) from time ``t`` [s] on, until it goes stale."""
        self._linear = finite_array(linear, 'linear velocity', (3,))
        self._angular = finite_array(angular, 'angular velocity', (3,))
        self._commanded_at = finite_time(t, 't')

    def stale(self, t: float) -> bool:
        """Whether the commanded twist is older than the timeout at ``t``."""
        return t - self._commanded_at > self._timeout

    def reached(self) -> bool:
        """Whether the jog has come to rest with no live command (the reference holds)."""
        state = self._state
        commanded = self._linear.any() or self._angular.any()
        resting = not (state.linear_velocity.any() or state.angular_velocity.any())
        return resting and (not commanded or self.stale(self._time))

    def restrain(self, position: np.ndarray, largest_lead: float) -> None:
        """Keep the reference within ``largest_lead`` [m] of the hand ``position``.

        A hand that cannot follow (a joint limit, the workspace's edge) must not be left
        behind by a jog that goes on: it would jump after the reference once free.
        """
        lead = self._state.position - position
        distance = float(np.linalg.norm(lead))
        if distance > largest_lead:
            self._state.position = position + lead * (largest_lead / distance)

    def sample(self, t: float) -> HandState:
        """Advance from the last sample to ``t`` [s] and return the state.

        ``t`` must not decrease (TrajectoryError otherwise); the same ``t`` returns the same
        state.
        """
        t, dt = time_step(t, self._time, 'jog time')
        if dt > 0.0:
            live = not self.stale(t)
            state = self._state
            linear = _toward(state.linear_velocity, self._linear if live else np.zeros(3),
                             self._max_acceleration * dt, self._max_speed)
            angular = _toward(state.angular_velocity, self._angular if live else np.zeros(3),
                              self._max_angular_acceleration * dt, self._max_angular_speed)
            rotation = rotation_of_vector(angular * dt) @ rotation_from_quaternion(
                state.orientation)
            orientation = quaternion_from_rotation(rotation)
            if float(orientation @ state.orientation) < 0.0:
                orientation = -orientation   # keep the quaternion sign continuous
            self._state = HandState._trusted(state.position + linear * dt, orientation,
                                             linear, angular)
            self._time = t
        return self._state.copy()
