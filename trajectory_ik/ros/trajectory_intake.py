"""MultiDOFJointTrajectory messages to waypoint arrays, checked, and loaded off the control loop.

Turning a message of thousands of points into arrays and a :class:`trajectory.HandTrajectory`
takes tens of milliseconds in Python; done in the subscription callback it would stall a
1 kHz control loop. :class:`BackgroundLoader` does it in a worker thread instead and hands the
result to the next tick; small messages (and lock-step runs) are converted at once.
"""
from __future__ import annotations

from dataclasses import dataclass
import sys
import threading
from typing import Optional

import numpy as np

from trajectory_ik.core.trajectory import TrajectoryError
from trajectory_ik.ros.conversions import time_to_seconds

# A quaternion this far from unit length is worth a word in the log (it is normalised anyway).
QUATERNION_NORM_TOLERANCE = 1e-3


@dataclass
class Waypoints:
    """The content of one trajectory message, as arrays.

    Attributes:
        stamp: header stamp [s]; 0 means "start on receipt".
        times: time_from_start per point [s] (N,).
        positions: (N,3) [m]; orientations: (N,4) xyzw unit quaternions.
        linear_velocities, angular_velocities: (N,3) or None when not every point has one.
        notes: sanitising done (normalised quaternions), for the log.
    """

    stamp: float
    times: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    linear_velocities: Optional[np.ndarray]
    angular_velocities: Optional[np.ndarray]
    notes: list


def waypoints_from_message(msg, base_frame: str) -> Waypoints:
    """Check and convert a MultiDOFJointTrajectory; raise TrajectoryError saying what is wrong."""
    frame = msg.header.frame_id
    if frame and frame != base_frame:
        raise TrajectoryError(f"frame_id '{frame}' is not base_frame '{base_frame}'")
    points = msg.points
    if not points:
        raise TrajectoryError('it has no points')
    empty = next((i for i, p in enumerate(points) if not p.transforms), None)
    if empty is not None:
        raise TrajectoryError(f'point {empty} has no transform')
    transforms = [p.transforms[0] for p in points]
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in points])
    positions = np.array([(t.translation.x, t.translation.y, t.translation.z)
                          for t in transforms])
    orientations = np.array([(t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
                             for t in transforms])
    linear = angular = None
    if all(p.velocities for p in points):
        twists = [p.velocities[0] for p in points]
        linear = np.array([(v.linear.x, v.linear.y, v.linear.z) for v in twists])
        angular = np.array([(v.angular.x, v.angular.y, v.angular.z) for v in twists])
    for name, values in (('positions', positions), ('orientations', orientations),
                         ('velocities', linear), ('angular velocities', angular)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
            raise TrajectoryError(f'point {bad} has non-finite {name}')
    notes = []
    norms = np.linalg.norm(orientations, axis=1)
    if np.any(norms < 1e-9):
        raise TrajectoryError(f'point {int(np.argmin(norms))} has a zero quaternion')
    if np.any(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE):
        notes.append(f'{int(np.sum(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE))} '
                     'non-unit quaternions normalised')
    orientations = orientations / norms[:, None]
    if np.any(times < 0.0):
        raise TrajectoryError(f'point {int(np.argmax(times < 0.0))} has a negative '
                              'time_from_start')
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        bad = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise TrajectoryError(f'time_from_start is not strictly increasing at point {bad} '
                              f'({times[bad - 1]:.6f} s, then {times[bad]:.6f} s)')
    return Waypoints(stamp=time_to_seconds(msg.header.stamp), times=times,
                     positions=positions, orientations=orientations,
                     linear_velocities=linear, angular_velocities=angular, notes=notes)


class BackgroundLoader:
    """Run one conversion job at a time in a worker thread; the newest request wins.

    ``submit(job)`` starts ``job()`` (a callable returning a result or raising); ``poll()``
    returns ``(result, error)`` once, when the newest job has finished, else None. A job
    submitted while another runs supersedes it (the older result is dropped).
    """

    # A short GIL switch interval keeps the control thread's latency low while a big job
    # runs (Python's default, 5 ms, would delay a 1 kHz tick by several periods).
    SWITCH_INTERVAL_S = 0.0002

    def __init__(self):
        self._lock = threading.Lock()
        self._generation = 0
        self._done: Optional[tuple] = None
        if sys.getswitchinterval() > self.SWITCH_INTERVAL_S:
            sys.setswitchinterval(self.SWITCH_INTERVAL_S)

    def submit(self, job) -> None:
        """Start ``job`` in a new daemon thread, superseding any running one."""
        with self._lock:
            self._generation += 1
            generation = self._generation
            self._done = None

        def run():
            try:
                outcome = (job(), None)
            except Exception as exc:  # handed to the control thread to report
                outcome = (None, exc)
            with self._lock:
                if generation == self._generation:
                    self._done = outcome

        threading.Thread(target=run, name='trajectory-loader', daemon=True).start()

    def poll(self) -> Optional[tuple]:
        """``(result, error)`` of the newest finished job, once; None while none is ready."""
        with self._lock:
            done, self._done = self._done, None
        return done
