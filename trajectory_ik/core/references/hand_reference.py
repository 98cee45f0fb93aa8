"""traj(t), the hand reference: where it comes from, and switching sources without a jump.

One source at a time gives the reference: timed waypoints (:class:`~.trajectory.
HandTrajectory`), a streamed target pose (:class:`~.streamed.PoseTargetFollower`) or a
jogging twist (:class:`~.streamed.TwistJog`). Each new source starts from the reference's
present state (pose and velocity), so replacing one by another never makes the reference, and
so the command, jump. A trajectory stamped to start later waits as *pending* and takes over at
its start time.

A waypoint at time 0 is how most clients begin a trajectory: at the hand's pose as *they*
computed it (a TF lookup, their own kinematics), never bit-identical to ours. Such a first
waypoint is accepted when it lies within ``start_tolerance`` of the reference or of the
measured hand, and folded into the first segment: the curve starts at the reference and
reaches the next waypoint on time.

Orientation tracking switched on mid-motion starts from the hand's present orientation: an
offset rotation is applied to the source's orientations until the next source is installed.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.references.streamed import PoseTargetFollower
from trajectory_ik.core.references.streamed import StreamedReference
from trajectory_ik.core.references.streamed import TwistJog
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.references.trajectory import HandTrajectory
from trajectory_ik.core.rotations import quaternion_from_rotation

_IDENTITY = np.eye(3)   # shared and read-only: "no orientation offset"
_IDENTITY.flags.writeable = False


class Waypoints:
    """Timed hand waypoints as arrays, times relative to the trajectory's start.

    Args:
        times: (N,) [s], strictly increasing, ≥ 0.
        positions: (N, 3) [m].
        orientations: (N, 4) xyzw quaternions, or None to keep the hand's orientation.
        linear_velocities: (N, 3) [m/s] or None (estimated).
        angular_velocities: (N, 3) [rad/s] or None (estimated).
    """

    def __init__(self, times, positions, orientations=None, linear_velocities=None,
                 angular_velocities=None):
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.orientations = None if orientations is None else np.asarray(orientations, float)
        self.linear_velocities = linear_velocities
        self.angular_velocities = angular_velocities

    def without_first(self) -> 'Waypoints':
        """The same waypoints but the first."""
        def rest(values):
            return None if values is None else np.asarray(values)[1:]
        return Waypoints(self.times[1:], self.positions[1:], rest(self.orientations),
                         rest(self.linear_velocities), rest(self.angular_velocities))

    def build(self, start: HandState, start_time: float) -> HandTrajectory:
        """The trajectory from ``start`` (the reference at ``start_time``) through them."""
        return HandTrajectory(start, start_time, self.times, self.positions, self.orientations,
                              linear_velocities=self.linear_velocities,
                              angular_velocities=self.angular_velocities)


def fold_first_waypoint(waypoints: Waypoints, reference: HandState,
                        measured: Optional[HandState], tolerance) -> Waypoints:
    """Drop a waypoint at time 0 that is within ``tolerance`` of the reference or the hand.

    Args:
        waypoints: as received.
        reference: the reference now.
        measured: the measured hand now, if known.
        tolerance: (metres, radians).

    Raises:
        TrajectoryError: if the first waypoint is at time 0 but too far from both, with both
            distances and the tolerance.
    """
    if len(waypoints.times) == 0 or waypoints.times[0] != 0.0:
        return waypoints
    position = waypoints.positions[0]
    orientation = None if waypoints.orientations is None else waypoints.orientations[0]
    metres, radians = float(tolerance[0]), float(tolerance[1])
    candidates = [('the reference', reference.distance_to(position, orientation))]
    if measured is not None:
        candidates.append(('the measured hand', measured.distance_to(position, orientation)))
    if any(d <= metres and a <= radians for _, (d, a) in candidates):
        if len(waypoints.times) == 1:
            raise TrajectoryError('a trajectory needs a waypoint with a time > 0')
        return waypoints.without_first()
    away = ' and '.join(f'{1e3 * d:.2f} mm and {a:.3g} rad from {what}'
                        for what, (d, a) in candidates)
    raise TrajectoryError(f'its waypoint at time 0 is {away}, beyond start_tolerance '
                          f'({1e3 * metres:g} mm, {radians:g} rad)')


class HandReference:
    """The present source of the hand reference, and the one waiting to start.

    Args:
        dt: the control period [s] (a held pose is a one-point trajectory of that length).
    """

    def __init__(self, dt: float):
        self.dt = dt
        self.source = None          # HandTrajectory, PoseTargetFollower or TwistJog
        self._pending: Optional[tuple] = None      # (start time, builder) of a trajectory
        self._offset = _IDENTITY    # applied to the source's orientations (world frame)
        self._holding = False       # the source is a held pose

    def sample(self, t: float) -> HandState:
        """The reference at time ``t`` [s]."""
        source = self.source
        if isinstance(source, StreamedReference):
            t = max(t, source.time)   # it integrates forward only
        return self._offset_applied(source.sample(t))

    def predict(self, t: float) -> HandState:
        """The reference at time ``t`` [s] without moving a streamed one on to it.

        A streamed reference integrates forward only: sampled ahead (to look where braking
        would stop the hand), it would then stand still until the present caught up. Beyond
        its last sample it is extrapolated at its velocity instead.
        """
        source = self.source
        if not isinstance(source, StreamedReference) or t <= source.time:
            return self.sample(t)
        state = source.sample(source.time)
        state.position = state.position + state.linear_velocity * (t - source.time)
        return self._offset_applied(state)

    def _offset_applied(self, state: HandState) -> HandState:
        """``state`` with the orientation offset applied (see :meth:`align_orientation`)."""
        if self._offset is _IDENTITY:
            return state
        rotation = self._offset @ state.rotation()
        return HandState(state.position, quaternion_from_rotation(rotation),
                         state.linear_velocity, self._offset @ state.angular_velocity)

    def moving(self, t: float) -> bool:
        """Whether the reference still moves at ``t`` (or a trajectory waits to start)."""
        source = self.source
        if self._pending is not None:
            return True
        if self._holding:
            return False
        if isinstance(source, StreamedReference):
            return not source.reached()
        return source is not None and not source.finished(t)

    def install(self, source) -> None:
        """Make ``source`` the reference now (it was built from the present reference)."""
        self.source = source
        self._pending = None
        self._offset = _IDENTITY
        self._holding = False

    def hold(self, t: float, pose: HandState) -> None:
        """The reference becomes the fixed ``pose`` from ``t`` on."""
        rest = HandState.at_rest(pose.position, pose.orientation)
        self.install(HandTrajectory(rest, t, [self.dt], rest.position[None, :],
                                    rest.orientation[None, :]))
        self._holding = True   # a one-point curve to itself: it never moves

    def schedule(self, start_time: float, build: Callable) -> None:
        """Let ``build(start_time, reference then)`` become the reference at ``start_time``."""
        self._pending = (start_time, build)

    def start_due(self, t: float) -> None:
        """Install the pending trajectory if it starts by ``t``."""
        if self._pending is not None and t >= self._pending[0]:
            start, build = self._pending
            self.install(build(start, self.sample(start)))

    def _streaming(self, kind, t: float, limits: dict):
        """The source as a ``kind`` of :class:`StreamedReference`: itself, or a new one now."""
        if self._offset is not _IDENTITY or not isinstance(self.source, kind):
            self.install(kind(self.sample(t), t, **limits))
        self._pending = None
        return self.source

    def follow_pose(self, t: float, position, orientation, limits: dict) -> None:
        """Stream a target pose (orientation None: keep it), approached within ``limits``."""
        self._streaming(PoseTargetFollower, t, limits).set_target(position, orientation)

    def jog(self, t: float, linear, angular, limits: dict) -> None:
        """Move the reference at the twist (linear [m/s], angular [rad/s], base frame)."""
        self._streaming(TwistJog, t, limits).set_twist(t, linear, angular)

    def set_limits(self, follower_limits: dict, jog_limits: dict) -> None:
        """New limits for a streamed target or a jog in progress."""
        if isinstance(self.source, PoseTargetFollower):
            self.source.set_limits(**follower_limits)
        elif isinstance(self.source, TwistJog):
            self.source.set_limits(**jog_limits)

    def align_orientation(self, t: float, hand_rotation: np.ndarray,
                          reference_rotation: Optional[np.ndarray] = None) -> None:
        """Offset the source's orientations so that the reference points as the hand does.

        Args:
            t: now [s].
            hand_rotation: the (virtual) hand's rotation now.
            reference_rotation: the reference's rotation now (default: sampled at ``t``).
        """
        reference = (self.sample(t).rotation() if reference_rotation is None
                     else reference_rotation)
        raw = self._offset.T @ reference
        offset = hand_rotation @ raw.T
        self._offset = _IDENTITY if np.array_equal(offset, _IDENTITY) else offset
