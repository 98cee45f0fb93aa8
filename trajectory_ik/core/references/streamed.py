"""Streamed hand references: a target pose approached within limits, and jogging at a twist.

:class:`PoseTargetFollower` is the hand reference behind ``~/target_pose``: it moves toward
the newest target without overshoot and holds it once there. :class:`TwistJog` is the one behind
``~/target_twist``: it moves at the newest commanded twist and stops smoothly without one. Both
are a :class:`StreamedReference`: each sample integrates one step forward from the last (a
sample may not go back before it), starting from the reference's state (pose and velocity), so
neither makes the reference jump; their limits are each > 0, all checked before any changes.

Positions [m], quaternions xyzw, velocities [m/s] and [rad/s] in the base frame, times [s].
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.core.values import finite_array
from trajectory_ik.core.values import finite_time
from trajectory_ik.core.values import positive_number
from trajectory_ik.core.values import unit_quaternions


def toward(velocity: np.ndarray, wanted: np.ndarray, largest_change: float,
           largest_size: float = math.inf) -> np.ndarray:
    """``velocity`` moved toward ``wanted`` by at most ``largest_change``, capped in size."""
    if float(np.linalg.norm(wanted)) > largest_size:
        wanted = wanted * (largest_size / float(np.linalg.norm(wanted)))
    change = wanted - velocity
    size = float(np.linalg.norm(change))
    if size > largest_change:
        change *= largest_change / size
    return velocity + change


def _taken_back(lead: np.ndarray, velocity: np.ndarray, largest: float) -> np.ndarray:
    """A lead [m] longer than ``largest`` taken back along ``velocity`` to that length.

    Back the way the reference came; where that cannot make it short enough (it went aside, a
    turn while held), straight toward the hand.
    """
    distance = float(np.linalg.norm(lead))
    speed = float(np.linalg.norm(velocity))
    way = velocity / speed if speed > 0.0 else lead / distance
    along = float(lead @ way)
    across = distance * distance - along * along
    if along > 0.0 and across < largest * largest:
        return lead - way * (along - math.sqrt(largest * largest - across))
    return lead * (largest / distance)


# A hand held back that keeps less than this share of the jog's speed does not follow: the jog
# holds (a hand that keeps more is followed at its pace).
FOLLOWING_SHARE = 0.1


def _paced(velocity: np.ndarray, hand_velocity: np.ndarray) -> np.ndarray:
    """``velocity`` [m/s] slowed to the pace the hand keeps along it (none: stopped)."""
    speed = float(np.linalg.norm(velocity))
    if not speed > 0.0:
        return np.zeros(3)
    way = velocity / speed
    return way * min(speed, max(0.0, float(hand_velocity @ way)))


def _velocity_between(before: Optional[tuple], after: tuple) -> np.ndarray:
    """The velocity [m/s] between two (position [m], time [s]); zero without a time between."""
    if before is None or not after[1] > before[1]:
        return np.zeros(3)
    return (after[0] - before[0]) / (after[1] - before[1])


def _sign_kept(quaternion: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """``quaternion`` with the sign that keeps it continuous with ``previous``."""
    return -quaternion if float(quaternion @ previous) < 0.0 else quaternion


class StreamedReference:
    """A hand reference integrated one step per sample, within limits (see the module docstring).

    Args:
        start: the reference state now; it continues from its pose and velocity.
        start_time: absolute time [s] of ``start``.
        limits: the subclass's limits by name (:attr:`LIMITS`).

    Attributes:
        time: the time of the last sample [s] (samples may not go back before it).
        the limits: one attribute each, by name (change them with :meth:`set_limits`).
    """

    #: The names of the limits.
    LIMITS: tuple = ()
    #: What its time is called in the error for a time that goes back.
    CLOCK = 'time'

    def __init__(self, start: HandState, start_time: float, **limits):
        if not isinstance(start, HandState):
            raise TrajectoryError(f'start must be a HandState, got {type(start).__name__}.')
        self._time = finite_time(start_time, 'start_time')
        self._state = start.copy()
        self.set_limits(**limits)

    @property
    def time(self) -> float:
        """The time of the last sample [s] (samples may not go back before it)."""
        return self._time

    def set_limits(self, **limits) -> None:
        """Change the limits given (each > 0, units as for the constructor); None keeps one.

        All values are checked before any is changed.
        """
        unknown = sorted(set(limits) - set(self.LIMITS))
        if unknown:
            raise TypeError(f'{type(self).__name__} has no limits {unknown}')
        checked = {name: positive_number(value, name) for name, value in limits.items()
                   if value is not None}
        vars(self).update(checked)

    def sample(self, t: float) -> HandState:
        """Advance from the last sample to ``t`` [s] and return the state.

        ``t`` must not decrease (TrajectoryError otherwise); the same ``t`` returns the same
        state.
        """
        t = finite_time(t, 't')
        if t < self._time:
            raise TrajectoryError(f'{self.CLOCK} must not decrease, got t = {t} after t = '
                                  f'{self._time}.')
        if t > self._time:
            self._state = self._step(t, t - self._time)
            self._time = t
        return self._state.copy()

    def _step(self, t: float, dt: float) -> HandState:
        """The state after one step of ``dt`` [s], ending at ``t`` [s]."""
        raise NotImplementedError


class PoseTargetFollower(StreamedReference):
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

    LIMITS = ('max_linear_speed', 'max_linear_acceleration', 'max_angular_speed')
    CLOCK = 'follower time'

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
        super().__init__(start, start_time, max_linear_speed=max_linear_speed,
                         max_linear_acceleration=max_linear_acceleration,
                         max_angular_speed=max_angular_speed)
        self._target_position = start.position.copy()
        self._target_orientation = start.orientation.copy()

    @property
    def target_position(self) -> np.ndarray:
        """Copy of the target position [m]."""
        return self._target_position.copy()

    def set_target(self, position, orientation=None) -> None:
        """Aim at ``position`` [m] and ``orientation`` (xyzw; None keeps the orientation target).

        The reference continues from its current state, so its velocity does not jump.
        """
        position = finite_array(position, 'target position', (3,))
        if orientation is not None:
            self._target_orientation = unit_quaternions(orientation, 'target orientation', (4,))
        self._target_position = position

    def reached(self, *, tolerance: float = 1e-6) -> bool:
        """Return whether the last sample is at the target and at rest.

        Args:
            tolerance: bound on the distance [m], the angle [rad] and the speeds [m/s, rad/s].
        """
        state = self._state
        distance, angle = state.distance_to(self._target_position, self._target_orientation)
        return (distance <= tolerance and angle <= tolerance
                and float(np.linalg.norm(state.linear_velocity)) <= tolerance
                and float(np.linalg.norm(state.angular_velocity)) <= tolerance)

    def _step(self, t: float, dt: float) -> HandState:
        position, linear_velocity = self._step_position(dt)
        orientation, angular_velocity = self._step_orientation(dt)
        return HandState._trusted(position, orientation, linear_velocity, angular_velocity)

    def _step_position(self, dt: float) -> tuple:
        """Return the position [m] and velocity [m/s] after one step of ``dt`` [s]."""
        position, velocity = self._state.position, self._state.linear_velocity
        acceleration = self.max_linear_acceleration
        budget = acceleration * dt
        error = self._target_position - position
        distance = float(np.linalg.norm(error))
        if distance <= 0.5 * acceleration * dt * dt and np.linalg.norm(velocity) <= budget:
            return self._target_position.copy(), np.zeros(3)
        direction = error / distance if distance > 0.0 else np.zeros(3)
        along = float(direction @ velocity)
        braking = 2.0 * distance / (dt + math.sqrt(dt * dt + 2.0 * distance / acceleration))
        desired = min(self.max_linear_speed, braking)
        if desired >= along:
            # Speed up (or turn): the step toward the desired velocity, clipped to the budget,
            # stays inside the speed ball (convexity) and never exceeds the braking speed.
            new_velocity = toward(velocity, desired * direction, budget)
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
        error = pin.log3(rotation_from_quaternion(self._target_orientation) @ rotation.T)
        angle = float(np.linalg.norm(error))
        largest = self.max_angular_speed * dt
        if angle <= largest:
            turn = error
            new_orientation = self._target_orientation.copy()
        else:
            turn = error * (largest / angle)
            new_orientation = quaternion_from_rotation(pin.exp3(turn) @ rotation)
        return _sign_kept(new_orientation, orientation), turn / dt


class TwistJog(StreamedReference):
    """A reference moving at the commanded twist, within speed and acceleration limits.

    Each sample integrates one step toward the newest commanded twist (base frame), its change
    bounded by the acceleration limits and its size by the speed limits; a twist older than
    ``timeout`` counts as zero, so the hand brakes to a stop at the acceleration limit. Position
    and orientation are integrated semi-implicitly (p += v·Δt, R = exp(ω Δt)·R), so a pure
    angular twist turns the hand about its own origin and leaves the position exactly in place.

    Args:
        start: the reference now; the jog continues from its pose and velocity.
        start_time: absolute time of ``start`` [s].
        max_linear_speed, max_angular_speed: speed limits [m/s, rad/s], > 0.
        max_linear_acceleration, max_angular_acceleration: [m/s², rad/s²], > 0.
        timeout: a twist older than this counts as zero [s], > 0.
    """

    LIMITS = ('max_linear_speed', 'max_angular_speed', 'max_linear_acceleration',
              'max_angular_acceleration', 'timeout')
    CLOCK = 'jog time'

    def __init__(self, start: HandState, start_time: float, *, max_linear_speed: float,
                 max_angular_speed: float, max_linear_acceleration: float,
                 max_angular_acceleration: float, timeout: float):
        super().__init__(start, start_time, max_linear_speed=max_linear_speed,
                         max_angular_speed=max_angular_speed,
                         max_linear_acceleration=max_linear_acceleration,
                         max_angular_acceleration=max_angular_acceleration, timeout=timeout)
        self._linear = np.zeros(3)
        self._angular = np.zeros(3)
        self._commanded_at = -math.inf
        self._held_back: Optional[np.ndarray] = None   # where the hand could not follow
        self._turned_from: Optional[np.ndarray] = None  # the hold the jog turned back from
        self._hand: Optional[tuple] = None   # (hand position [m], jog time [s]) last restrained

    def set_twist(self, t: float, linear, angular) -> None:
        """Command a twist (base frame) from time ``t`` [s] on, until it goes stale."""
        self._linear = finite_array(linear, 'linear velocity', (3,))
        self._angular = finite_array(angular, 'angular velocity', (3,))
        self._commanded_at = finite_time(t, 't')

    def stale(self, t: float) -> bool:
        """Whether the commanded twist is older than the timeout at ``t``."""
        return t - self._commanded_at > self.timeout

    def reached(self) -> bool:
        """Whether the jog has come to rest with no live command (the reference holds)."""
        commanded = self._linear.any() or self._angular.any()
        return self._state.resting and (not commanded or self.stale(self._time))

    def restrain(self, position: np.ndarray, largest_lead: float) -> None:
        """Keep the reference within ``largest_lead`` [m] of the hand ``position`` (each tick).

        A hand that cannot follow (a joint limit, the workspace's edge) must not be left
        behind by a jog that goes on: it would jump after the reference once free. The
        reference is taken back the way it came, slowed to the pace the hand keeps along it,
        and where the hand keeps less than :data:`FOLLOWING_SHARE` of the jog's speed it holds
        while the jog pushes on that way, until the hand has caught up or the jog turns.
        (Re-centred on the hand, it kept the hand's sideways drift: a hand pushed against the
        edge of its reach slid along it after a reference that never rested. Stopped dead, it
        went on in jerks behind a hand that follows slowly, such as a stretched arm jogged
        back in.) The way back from a hold is not held: a stretched arm leaves its straight
        pose slowly, and held, it would never leave it.
        """
        state = self._state
        last, self._hand = self._hand, (position.copy(), self._time)
        lead = state.position - position
        distance = float(np.linalg.norm(lead))
        if distance <= largest_lead:
            if distance < 0.5 * largest_lead:
                self._held_back = None       # the hand has caught up
            return
        velocity = state.linear_velocity
        lead = _taken_back(lead, velocity, largest_lead)
        state.position = position + lead
        state.linear_velocity = _paced(velocity, _velocity_between(last, self._hand))
        ahead = lead / largest_lead
        pushed = self._linear
        stalled = (float(np.linalg.norm(state.linear_velocity))
                   < FOLLOWING_SHARE * float(np.linalg.norm(pushed)))
        if stalled and pushed @ ahead > 0.0 and (self._turned_from is None
                                                 or pushed @ self._turned_from > 0.0):
            self._held_back, self._turned_from = ahead, None

    def _step(self, t: float, dt: float) -> HandState:
        live = not self.stale(t)
        state = self._state
        wanted = self._linear if live else np.zeros(3)
        if self._held_back is not None:
            if wanted @ self._held_back > 0.0:
                wanted = np.zeros(3)       # still pushed where the hand cannot follow: it holds
            else:   # turned back
                self._turned_from = self._held_back
                self._held_back = None
        linear = toward(state.linear_velocity, wanted,
                        self.max_linear_acceleration * dt, self.max_linear_speed)
        angular = toward(state.angular_velocity, self._angular if live else np.zeros(3),
                         self.max_angular_acceleration * dt, self.max_angular_speed)
        rotation = pin.exp3(angular * dt) @ rotation_from_quaternion(state.orientation)
        orientation = _sign_kept(quaternion_from_rotation(rotation), state.orientation)
        return HandState._trusted(state.position + linear * dt, orientation, linear, angular)
