"""A streamed single target pose, approached at bounded speed and acceleration.

:class:`PoseTargetFollower` is the hand reference behind ``~/target_pose``: it moves toward
the newest target without overshoot and holds it once there. Positions [m], quaternions xyzw,
velocities [m/s] and [rad/s] in the base frame, times [s].
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.rotations import angle_between
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.core.rotations import rotation_of_vector
from trajectory_ik.core.rotations import rotation_vector
from trajectory_ik.core.values import finite_array
from trajectory_ik.core.values import finite_time
from trajectory_ik.core.values import positive_number
from trajectory_ik.core.values import time_step
from trajectory_ik.core.values import unit_quaternions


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
        self._time = finite_time(start_time, 'start_time')
        self._state = start.copy()
        self._target_position = start.position.copy()
        self._target_orientation = start.orientation.copy()
        self._max_speed = positive_number(max_linear_speed, 'max_linear_speed')
        self._max_acceleration = positive_number(max_linear_acceleration,
                                                 'max_linear_acceleration')
        self._max_angular_speed = positive_number(max_angular_speed, 'max_angular_speed')

    @property
    def time(self) -> float:
        """The time of the last sample [s] (samples may not go back before it)."""
        return self._time

    @property
    def target_position(self) -> np.ndarray:
        """Copy of the target position [m]."""
        return self._target_position.copy()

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
        position = finite_array(position, 'target position', (3,))
        if orientation is not None:
            self._target_orientation = unit_quaternions(orientation, 'target orientation', (4,))
        self._target_position = position

    def set_limits(self, *, max_linear_speed=None, max_linear_acceleration=None,
                   max_angular_speed=None) -> None:
        """Change the limits given (each > 0, same units as the constructor); None keeps one.

        All values are checked before any is changed.
        """
        speed = self._max_speed if max_linear_speed is None else positive_number(
            max_linear_speed, 'max_linear_speed')
        acceleration = (self._max_acceleration if max_linear_acceleration is None
                        else positive_number(max_linear_acceleration,
                                             'max_linear_acceleration'))
        angular = self._max_angular_speed if max_angular_speed is None else positive_number(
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
        angle = angle_between(state.orientation, self._target_orientation)
        return (distance <= tolerance and angle <= tolerance
                and float(np.linalg.norm(state.linear_velocity)) <= tolerance
                and float(np.linalg.norm(state.angular_velocity)) <= tolerance)

    def sample(self, t: float) -> HandState:
        """Advance from the last sampled time to absolute time ``t`` [s] and return the state.

        ``t`` must not decrease (TrajectoryError otherwise); the same ``t`` returns the same
        state.
        """
        t, dt = time_step(t, self._time, 'follower time')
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
        rotation = rotation_from_quaternion(orientation)
        # The error as a rotation vector in the base frame: target = exp(error) · R.
        error = rotation_vector(rotation_from_quaternion(self._target_orientation) @ rotation.T)
        angle = float(np.linalg.norm(error))
        largest = self._max_angular_speed * dt
        if angle <= largest:
            turn = error
            new_orientation = self._target_orientation.copy()
        else:
            turn = error * (largest / angle)
            new_orientation = quaternion_from_rotation(rotation_of_vector(turn) @ rotation)
        if float(new_orientation @ orientation) < 0.0:
            new_orientation = -new_orientation   # keep the quaternion sign continuous
        return new_orientation, turn / dt
