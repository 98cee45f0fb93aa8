"""MultiDOFJointTrajectory messages to checked waypoints, in base_frame, off the control loop.

:func:`trajectory_from_message` checks a message and turns it into arrays;
:func:`frame_placement` and :func:`in_base_frame` re-express waypoints given in another link of
the robot (one fixed to the base, or moved only by joints the controller does not command) in
``base_frame``.
:class:`TrajectoryIntake` hands them to the controller: at once for small messages and in
lock-step, in a worker thread for big ones (turning thousands of points into a curve takes
tens of milliseconds, which would stall a 1 kHz loop), the result collected by the next tick.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from dataclasses import field
import sys
from typing import Optional

import numpy as np

from trajectory_ik.core.errors import TrajectoryError
from trajectory_ik.core.references.hand_reference import Waypoints
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.conversions import vector_array

#: A quaternion this far from unit length is worth a word in the log (it is normalised anyway).
QUATERNION_NORM_TOLERANCE = 1e-3
#: Trajectories with more points are converted in a worker thread.
BACKGROUND_POINTS = 200
#: A trajectory converted in the background starts this long after receipt at the earliest [s].
BACKGROUND_MARGIN_S = 0.05
#: A short GIL switch interval keeps the control thread's latency low while a big conversion
#: runs (Python's default, 5 ms, would delay a 1 kHz tick by several periods) [s].
SWITCH_INTERVAL_S = 0.0002


@dataclass
class ReceivedTrajectory:
    """One trajectory message, checked, as arrays.

    Attributes:
        stamp: the header stamp (sec, nanosec): the trajectory's identity, and its start
            time (0: on receipt).
        frame_id: the frame the waypoints are given in ('' = base_frame).
        waypoints: times from start [s], positions [m], unit quaternions (xyzw), velocities.
        notes: what was sanitised (normalised quaternions), for the log.
    """

    stamp: tuple
    frame_id: str
    waypoints: Waypoints
    notes: list = field(default_factory=list)

    @property
    def start_stamp(self) -> float:
        """The header stamp in seconds (0: start on receipt)."""
        return self.stamp[0] + 1e-9 * self.stamp[1]


def trajectory_from_message(msg) -> ReceivedTrajectory:
    """Check and convert a MultiDOFJointTrajectory.

    Raises:
        TrajectoryError: saying what is wrong (no points, a point without a transform,
            non-finite values, zero quaternions, times not strictly increasing or negative).
    """
    points = msg.points
    if not points:
        raise TrajectoryError('it has no points')
    empty = next((i for i, p in enumerate(points) if not p.transforms), None)
    if empty is not None:
        raise TrajectoryError(f'point {empty} has no transform')
    times = np.array([time_to_seconds(p.time_from_start) for p in points])
    poses = [pose_arrays(p.transforms[0]) for p in points]
    positions = np.array([position for position, _ in poses])
    orientations = np.array([orientation for _, orientation in poses])
    linear = angular = None
    if all(p.velocities for p in points):
        linear = np.array([vector_array(p.velocities[0].linear) for p in points])
        angular = np.array([vector_array(p.velocities[0].angular) for p in points])
    for name, values in (('positions', positions), ('orientations', orientations),
                         ('velocities', linear), ('angular velocities', angular)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
            raise TrajectoryError(f'point {bad} has non-finite {name}')
    notes = []
    norms = np.linalg.norm(orientations, axis=1)
    if np.any(norms < 1e-9):
        raise TrajectoryError(f'point {int(np.argmin(norms))} has a zero quaternion')
    off = int(np.sum(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE))
    if off:
        notes.append(f'{off} non-unit quaternions normalised')
    if np.any(times < 0.0):
        raise TrajectoryError(f'point {int(np.argmax(times < 0.0))} has a negative '
                              'time_from_start')
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        bad = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise TrajectoryError(f'time_from_start is not strictly increasing at point {bad} '
                              f'({times[bad - 1]:.6f} s, then {times[bad]:.6f} s)')
    return ReceivedTrajectory(
        stamp=(msg.header.stamp.sec, msg.header.stamp.nanosec), frame_id=msg.header.frame_id,
        waypoints=Waypoints(times, positions, orientations / norms[:, None], linear, angular),
        notes=notes)


def _moves_with(model, frame: str) -> list:
    """The controlled joints that move ``frame`` relative to base_frame (by name)."""
    pin_model = model.model
    joint = pin_model.frames[pin_model.getFrameId(frame)].parentJoint
    controlled = set(model.joint_names)
    moving = []
    while joint != 0:
        if pin_model.names[joint] in controlled:
            moving.append(pin_model.names[joint])
        joint = pin_model.parents[joint]
    return moving[::-1]   # root first


def frame_placement(model, frame: str, q: np.ndarray):
    """The pose (pin.SE3) of the link ``frame`` in base_frame; None for base_frame itself.

    Args:
        model: the :class:`~trajectory_ik.core.robot_model.RobotModel`.
        frame: a ``header.frame_id`` ('' = base_frame).
        q: the measured joints (command order), which place the frame.

    Raises:
        TrajectoryError: if the frame is not a link of the robot the model knows, or moves
            with the controlled joints (waypoints must be fixed relative to the base).
    """
    if not frame or frame == model.base_frame:
        return None
    if not model.model.existFrame(frame):
        raise TrajectoryError(f"frame_id '{frame}' is not a link of the robot below "
                              f"base_frame '{model.base_frame}'")
    moving = _moves_with(model, frame)
    if moving:
        raise TrajectoryError(f"frame_id '{frame}' moves with the controlled joints "
                              f'{moving}: give waypoints in a frame fixed to the base')
    return model.frame_pose(q, frame)


def in_base_frame(received: ReceivedTrajectory, placement, base_frame: str
                  ) -> ReceivedTrajectory:
    """The waypoints re-expressed in ``base_frame`` through ``placement`` (None: as they are).

    Args:
        received: as from :func:`trajectory_from_message`.
        placement: the pose of their frame in base_frame, from :func:`frame_placement`.
        base_frame: its name.
    """
    if placement is None:
        return received
    rotation, origin = placement.rotation, placement.translation
    old = received.waypoints
    orientations = np.array([quaternion_from_rotation(rotation @ rotation_from_quaternion(o))
                             for o in old.orientations])

    def rotated(vectors):
        return None if vectors is None else np.asarray(vectors) @ rotation.T

    waypoints = Waypoints(old.times, old.positions @ rotation.T + origin, orientations,
                          rotated(old.linear_velocities), rotated(old.angular_velocities))
    return ReceivedTrajectory(received.stamp, base_frame, waypoints,
                              received.notes + [f"waypoints given in '{received.frame_id}', "
                                                f"transformed into '{base_frame}'"])


@dataclass
class IntakeOutcome:
    """What became of a trajectory message.

    Attributes:
        stamp: its header stamp (sec, nanosec), which identifies it.
        error: why it was rejected, or None if it was accepted.
        trajectory: the checked waypoints (None if it could not even be read).
        start: when it starts (controller time) [s], if accepted.
        late: how far its stamped start lay in the past, started now instead [s].
    """

    stamp: tuple
    error: Optional[str] = None
    trajectory: Optional[ReceivedTrajectory] = None
    start: float = 0.0
    late: float = 0.0


def start_time(received: ReceivedTrajectory, receipt: float, max_start_delay: float) -> float:
    """When a trajectory starts: its stamp, or the receipt when the stamp is zero.

    Raises:
        TrajectoryError: if the stamp lies further ahead than ``max_start_delay``.
    """
    stamp = received.start_stamp
    if stamp == 0.0:
        return receipt
    if stamp - receipt > max_start_delay:
        raise TrajectoryError(f'its start stamp is {stamp - receipt:.1f} s ahead '
                              f'(max_start_delay {max_start_delay:g} s): a clock mix-up?')
    return stamp


def _for_tracking(waypoints: Waypoints, track_orientation: bool) -> tuple:
    # Position-only tracking ignores waypoint orientations (often left as identity): the
    # reference keeps the hand's present orientation, so turning track_orientation on later
    # holds it rather than swinging the hand to whatever the message carried.
    return ((waypoints.times, waypoints.positions,
             waypoints.orientations if track_orientation else None),
            dict(linear_velocities=waypoints.linear_velocities,
                 angular_velocities=waypoints.angular_velocities if track_orientation else None))


class TrajectoryIntake:
    """Trajectory messages into the controller: checked, in base_frame, without stalling it.

    Args:
        controller: the :class:`~trajectory_ik.core.tracking_controller.TrackingController`.
        background_points: messages with more points are converted in a worker thread.
    """

    def __init__(self, controller, background_points: int = BACKGROUND_POINTS):
        self._controller = controller
        self._background_points = background_points
        # Each conversion in a worker thread; only the newest message's result is collected.
        self._workers = ThreadPoolExecutor(thread_name_prefix='trajectory-loader')
        self._converting: Optional[tuple] = None   # (its stamp, its Future)
        if sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)

    def receive(self, msg, receipt: float, *, max_start_delay: float, q: np.ndarray,
                immediate: bool = False) -> Optional[IntakeOutcome]:
        """Take a message received at controller time ``receipt`` [s].

        Returns the outcome when it is decided at once (a small message, or ``immediate``);
        None when it is being converted in the background (:meth:`collect` returns it).
        """
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        controller = self._controller
        track = controller.settings.track_orientation
        base = controller.model.base_frame
        try:   # here, not in a worker: the model's kinematics are the control thread's
            placement = frame_placement(controller.model, msg.header.frame_id, q)
        except TrajectoryError as exc:
            return IntakeOutcome(stamp, error=str(exc))

        def checked():
            # Pure code, no node and no model: it may run in a worker thread.
            received = in_base_frame(trajectory_from_message(msg), placement, base)
            arrays, velocities = _for_tracking(received.waypoints, track)
            return received, start_time(received, receipt, max_start_delay), arrays, velocities

        if immediate or len(msg.points) <= self._background_points:
            try:
                received, wanted, arrays, velocities = checked()
                used = controller.set_trajectory(wanted, *arrays, **velocities)
            except TrajectoryError as exc:
                return IntakeOutcome(stamp, error=str(exc))
            return IntakeOutcome(stamp, trajectory=received, start=used,
                                 late=max(0.0, used - wanted))

        measured = controller.measured_hand()

        def convert():
            received, wanted, arrays, velocities = checked()
            start = max(wanted, receipt + BACKGROUND_MARGIN_S)
            prepared = controller.prepare_trajectory(start, *arrays, **velocities,
                                                     measured_hand=measured)
            return received, wanted, start, arrays, velocities, prepared
        self._converting = (stamp, self._workers.submit(convert))
        return None

    def collect(self) -> Optional[IntakeOutcome]:
        """The outcome of a background conversion that finished, installed (call per tick)."""
        if self._converting is None or not self._converting[1].done():
            return None
        (stamp, converted), self._converting = self._converting, None
        error = converted.exception()
        if error is not None:
            return IntakeOutcome(stamp, error=str(error))
        received, wanted, start, arrays, velocities, prepared = converted.result()
        controller = self._controller
        try:
            if prepared is None:   # the reference could not be sampled ahead: build here
                start = controller.set_trajectory(start, *arrays, **velocities)
            else:
                controller.install_trajectory(start, prepared)
        except TrajectoryError as exc:
            return IntakeOutcome(stamp, error=str(exc))
        late = max(0.0, start - wanted - BACKGROUND_MARGIN_S)
        return IntakeOutcome(stamp, trajectory=received, start=start, late=late)
