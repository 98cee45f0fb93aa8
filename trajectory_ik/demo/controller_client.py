"""The demos' side of one ik_controller: trajectories out, hand paths and statuses in.

A demo listens to little: the controller's ``~/reference_path`` and ``~/executed_path`` (2 Hz,
the RViz outputs: pairs of r_n and the measured hand f(q_n) every 20 ms) and its
``~/trajectory_status``, so it hardly loads the machine. One :class:`ControllerClient` per
controller, by node name (``ik_controller``; ``left_ik`` and ``right_ik`` in the two-arm
demo), all on one node.
"""
from __future__ import annotations

import math
import time
from typing import Dict, Optional

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Transform
from geometry_msgs.msg import Twist
from nav_msgs.msg import Path
import numpy as np
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from trajectory_ik.core import TrajectoryError
from trajectory_ik.demo.recording import add_path
from trajectory_ik.ros.conversions import seconds_to_stamp


def spin_for(executor, seconds: float, condition=None) -> bool:
    """Spin for up to ``seconds`` of wall time, or until ``condition()`` holds."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if condition is not None and condition():
            return True
    return condition is None


def trajectory_message(times, positions, velocities):
    """A MultiDOFJointTrajectory of timed hand waypoints, stamp 0 (start on receipt).

    Args:
        times: from the start [s], (N,).
        positions: hand positions (N, 3) [m], base frame.
        velocities: hand velocities (N, 3) [m/s], base frame.
    """
    msg = MultiDOFJointTrajectory()
    for t, p, v in zip(times, positions, velocities):
        transform, twist = Transform(), Twist()
        (transform.translation.x, transform.translation.y,
         transform.translation.z) = (float(x) for x in p)
        twist.linear.x, twist.linear.y, twist.linear.z = (float(x) for x in v)
        sec, nanosec = seconds_to_stamp(t)
        msg.points.append(MultiDOFJointTrajectoryPoint(
            transforms=[transform], velocities=[twist],
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


class ControllerClient:
    """Sends one controller its trajectories and keeps what it reports of its hand.

    Args:
        node: the rclpy node to subscribe and publish on.
        name: the controller's node name.

    Attributes:
        node, name: as given.
        reference: stamp [s] -> reference position r_n [m].
        executed: stamp [s] -> measured hand position f(q_n) [m].
        statuses: trajectory statuses (``values`` as a dict) by sequence number.
        publisher: the ``~/trajectory`` publisher.
    """

    def __init__(self, node, name: str = 'ik_controller'):
        # Here, not above: importing it loads the whole controller package.
        from trajectory_ik.ros.ik_controller.status import STATUS_QOS

        self.node, self.name = node, name
        self.reference: Dict[float, np.ndarray] = {}
        self.executed: Dict[float, np.ndarray] = {}
        self.statuses: Dict[int, dict] = {}
        self._sent = 0
        node.create_subscription(Path, f'/{name}/reference_path',
                                 lambda m: add_path(m, self.reference), 10)
        node.create_subscription(Path, f'/{name}/executed_path',
                                 lambda m: add_path(m, self.executed), 10)
        node.create_subscription(DiagnosticStatus, f'/{name}/trajectory_status',
                                 self._on_status, STATUS_QOS)
        self.publisher = node.create_publisher(MultiDOFJointTrajectory, f'/{name}/trajectory',
                                               10)

    def _on_status(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        if values.get('sequence', '').isdigit():
            self.statuses.setdefault(int(values['sequence']), {}).update(
                {values.get('status'): values})

    @property
    def latest(self) -> float:
        """The newest instant both paths have reached [controller time, s] (−1: none)."""
        common = self.reference.keys() & self.executed.keys()
        return max(common) if common else -1.0

    def answers(self, path_listeners: int) -> bool:
        """Whether the controller is up: its paths come, and its trajectory topic is heard.

        Args:
            path_listeners: how many must listen to its executed path (this client among them).
        """
        return (self.latest > 0.0 and self.publisher.get_subscription_count() > 0
                and self.node.count_subscribers(f'/{self.name}/executed_path') >= path_listeners)

    def hand(self) -> np.ndarray:
        """The latest measured hand position [m]."""
        return self.executed[max(self.executed)]

    def pairs(self, since: float, until: float = math.inf) -> tuple:
        """(stamps, reference, executed) between two instants [s], in time order."""
        stamps = sorted(t for t in self.reference.keys() & self.executed.keys()
                        if since <= t <= until)
        return (np.array(stamps), np.array([self.reference[t] for t in stamps]).reshape(-1, 3),
                np.array([self.executed[t] for t in stamps]).reshape(-1, 3))

    def drawn(self, began: float, times: np.ndarray, positions: np.ndarray) -> dict:
        """The result of a trajectory (waypoints ``times``, ``positions``) begun at ``began``.

        Returns:
            ``reference`` and ``actual`` hand paths (N, 3) [m] until 0.3 s past its end, their
            ``times`` since ``began`` [s] and ``errors`` [m], its ``duration`` [s], ``length``
            [m] and ``began`` (:func:`.run.print_table` shows them).
        """
        stamps, reference, executed = self.pairs(began, began + times[-1] + 0.3)
        return dict(reference=reference, actual=executed, times=stamps - began,
                    errors=np.linalg.norm(reference - executed, axis=1), duration=times[-1],
                    length=float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))),
                    began=began)

    def send(self, times, positions, velocities) -> int:
        """Send timed hand waypoints (base frame), to start on receipt.

        Returns:
            The sequence number the controller's statuses give it (if it gets trajectories
            from this client only).
        """
        self.publisher.publish(trajectory_message(times, positions, velocities))
        self._sent += 1
        return self._sent

    def start_time(self, sequence: int) -> Optional[float]:
        """When trajectory ``sequence`` started [controller time, s]; None: not yet accepted.

        Raises:
            TrajectoryError: if the controller rejected it (with its reason).
        """
        decided = self.statuses.get(sequence, {})
        if 'rejected' in decided:
            reason = decided['rejected'].get('reason', '')
            raise TrajectoryError(f'{self.name} rejected the trajectory: {reason}')
        accepted = decided.get('accepted')
        return None if accepted is None else float(accepted['start_time'])
