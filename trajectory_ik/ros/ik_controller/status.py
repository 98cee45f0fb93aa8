"""What became of each trajectory, as a client can wait on it: ``~/trajectory_status``.

Every trajectory message gets a diagnostic_msgs/DiagnosticStatus when it is *accepted* or
*rejected* (with the reason); an accepted one gets a *running* status every
:data:`RUNNING_PERIOD_S` while it runs, and a last one when it has *finished* (the
reference reached its last waypoint) or was *aborted* (with the reason: a newer trajectory, a
streamed target or jog took over, joint states went stale, the arm was reset, an internal
fault). The topic is reliable and transient local, ten deep, so a client that subscribes after
sending still gets the news.

A status names its trajectory by the header stamp the client gave it: ``values`` holds
``stamp`` ("sec.nanosec", exact), ``stamp_sec``, ``stamp_nanosec``, ``status`` (the word
above, also the ``message``), ``reason``, ``sequence`` (the count of trajectories received,
for clients that send zero stamps), ``points``, and from acceptance on ``max_tracking_error_m``
(the largest |reference − measured hand| since it was accepted) and ``start_time``, and, with
collision avoidance, ``closest_collision_pair`` and ``closest_collision_distance_m`` (the
closest a checked pair came while it ran; empty if none came within the influence distance),
and from the first tick it runs on ``smallest_singular_value`` and ``manipulability`` (of the
Jacobian then) and ``min_smallest_singular_value`` and ``min_manipulability`` (the least since
it started: how near a singularity it went).
The level is OK for accepted and finished, WARN for aborted, ERROR for rejected.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

#: The status topic, relative to the node: ``/ik_controller/trajectory_status``.
STATUS_TOPIC = '~/trajectory_status'
#: Statuses kept for late subscribers.
STATUS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: While a trajectory runs, a *running* status this often [s of its time].
RUNNING_PERIOD_S = 0.5

LEVELS = {'accepted': DiagnosticStatus.OK, 'running': DiagnosticStatus.OK,
          'finished': DiagnosticStatus.OK,
          'aborted': DiagnosticStatus.WARN, 'rejected': DiagnosticStatus.ERROR}


def status_message(stamp: tuple, status: str, *, sequence: int, reason: str = '',
                   points: Optional[int] = None, start: Optional[float] = None,
                   max_error: Optional[float] = None,
                   closest: Optional[tuple] = None,
                   conditioning: Optional[tuple] = None) -> DiagnosticStatus:
    """One trajectory status (see the module docstring for its fields)."""
    sec, nanosec = stamp
    values = {'stamp': f'{sec}.{nanosec:09d}', 'stamp_sec': str(sec),
              'stamp_nanosec': str(nanosec), 'status': status, 'reason': reason,
              'sequence': str(sequence)}
    if points is not None:
        values['points'] = str(points)
    if start is not None:
        values['start_time'] = f'{start:.9f}'
    if max_error is not None:
        values['max_tracking_error_m'] = f'{max_error:.9g}'
    if closest is not None:
        pair, distance = closest
        values['closest_collision_pair'] = pair
        values['closest_collision_distance_m'] = '' if distance is None else f'{distance:.6g}'
    if conditioning is not None:
        for key, value in zip(('smallest_singular_value', 'manipulability',
                               'min_smallest_singular_value', 'min_manipulability'),
                              conditioning):
            values[key] = f'{value:.6g}'
    return DiagnosticStatus(level=LEVELS[status], name='trajectory', message=status,
                            hardware_id=f'{sec}.{nanosec:09d}',
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])


@dataclass
class _Active:
    stamp: tuple
    sequence: int
    points: int
    start: float
    max_error: float = 0.0
    closest_pair: str = ''
    closest_distance: Optional[float] = None
    conditioning: Optional[tuple] = None   # σ_min, manipulability now; their least so far
    running_due: float = 0.0


class TrajectoryProgress:
    """The trajectory being followed, and the statuses its life produces.

    Each method returns the status messages to publish, in order.
    """

    def __init__(self):
        self.active: Optional[_Active] = None
        self.received = 0

    def count(self) -> int:
        """Count one more trajectory received; return its sequence number."""
        self.received += 1
        return self.received

    def accepted(self, stamp: tuple, sequence: int, points: int, start: float) -> list:
        """A trajectory was accepted; one before it that still runs is aborted."""
        out = self.aborted('replaced by a newer trajectory')
        self.active = _Active(stamp, sequence, points, start, running_due=start + RUNNING_PERIOD_S)
        out.append(status_message(stamp, 'accepted', sequence=sequence, points=points,
                                  start=start, max_error=0.0))
        return out

    @staticmethod
    def rejected(stamp: tuple, sequence: int, reason: str) -> list:
        """A trajectory was rejected, with ``reason``."""
        return [status_message(stamp, 'rejected', sequence=sequence, reason=reason)]

    def observe(self, result, now: float, finished: bool, closest=None) -> list:
        """After a tick: its result, whether the reference ended, the closest pair.

        Args:
            result: the tick's :class:`~trajectory_ik.core.tick_result.TickResult` (its
                tracking error |r_n − f(q_n)| [m], smallest singular value and manipulability).
            now: its time [s].
            finished: whether the reference has reached the trajectory's end.
            closest: the tick's closest collision pair (with ``body_a``, ``body_b``,
                ``distance`` [m]), or None.
        """
        active = self.active
        if active is None or now < active.start:
            return []
        if result.tracking_error > active.max_error:
            active.max_error = result.tracking_error
        sigma, manipulability = result.smallest_singular_value, result.manipulability
        least = (sigma, manipulability) if active.conditioning is None else (
            min(sigma, active.conditioning[2]), min(manipulability, active.conditioning[3]))
        active.conditioning = (sigma, manipulability, *least)
        if closest is not None and (active.closest_distance is None
                                    or closest.distance < active.closest_distance):
            active.closest_pair = f'{closest.body_a} – {closest.body_b}'
            active.closest_distance = closest.distance
        if not finished:
            if now < active.running_due:
                return []
            active.running_due = max(active.running_due + RUNNING_PERIOD_S, now)
            return [self._status(active, 'running')]
        self.active = None
        return [self._status(active, 'finished')]

    def aborted(self, reason: str) -> list:
        """The running trajectory (if any) was given up, with ``reason``."""
        active, self.active = self.active, None
        return [] if active is None else [self._status(active, 'aborted', reason)]

    @staticmethod
    def _status(active: _Active, status: str, reason: str = '') -> DiagnosticStatus:
        return status_message(active.stamp, status, sequence=active.sequence, reason=reason,
                              points=active.points, start=active.start,
                              max_error=active.max_error,
                              closest=(active.closest_pair, active.closest_distance),
                              conditioning=active.conditioning)
