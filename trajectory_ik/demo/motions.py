"""What a demo does, trajectory by trajectory: the shape, arm_sim's control mode, a push.

The main demo draws a circle and a figure-eight (:data:`DEMO_MOTIONS`). The pliant demo
(``--pliant``, :data:`PLIANT_MOTIONS`) draws them with arm_sim in pliant mode (soft joints
following the controller's joint reference, see docs/method.md) and pushes the hand aside
during each, then draws the circle once more with stiff servos and the same push: the soft
arm yields and comes back onto its path, the stiff one hardly moves.

A push is two ``arm_sim/external_wrench`` messages, stamped (in the loop's time) for its start
and its end relative to the trajectory's start as the controller reports it, so in lock-step
it lands on the same physics step in every run.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from trajectory_ik.demo import example_paths as paths

WRENCH_TOPIC = '/arm_sim/external_wrench'
#: The deviation after a push counts from this long after its release [s].
RECOVERY_S = 1.0


@dataclass(frozen=True)
class Push:
    """A push on the hand (arm_sim's ``tip_frame``) during a trajectory.

    Attributes:
        start: when it starts, after the trajectory's start [s].
        duration: how long it lasts [s].
        force: [N], world axes.
    """

    start: float
    duration: float
    force: Tuple[float, float, float]

    @property
    def end(self) -> float:
        """When it ends, after the trajectory's start [s]."""
        return self.start + self.duration

    def messages(self, began: float) -> list:
        """The two WrenchStamped messages of a trajectory that began at ``began`` [s]."""
        from geometry_msgs.msg import WrenchStamped

        from trajectory_ik.ros.conversions import seconds_to_time

        start, end = WrenchStamped(), WrenchStamped()
        start.wrench.force.x, start.wrench.force.y, start.wrench.force.z = (
            float(f) for f in self.force)
        for msg, at in ((start, self.start), (end, self.end)):   # frame '': the tip_frame
            msg.header.stamp = seconds_to_time(began + at)
        return [start, end]

    def describe(self) -> str:
        """In words: '8 N along +y on the hand from 1.0 s to 1.8 s'."""
        force = np.asarray(self.force, dtype=float)
        axis = int(np.argmax(np.abs(force)))
        direction = ('+' if force[axis] > 0 else '-') + 'xyz'[axis]
        return (f'{np.linalg.norm(force):.0f} N along {direction} on the hand from '
                f'{self.start:.1f} s to {self.end:.1f} s')


@dataclass(frozen=True)
class Motion:
    """One trajectory of a demo.

    Attributes:
        label: its name in the table and the animation.
        shape: 'circle' or 'figure-eight', through the hand's position.
        control_mode: arm_sim's ``control_mode`` for it; None: as arm_sim runs.
        push: a push during it, or None.
    """

    label: str
    shape: str
    control_mode: Optional[str] = None
    push: Optional[Push] = None


#: The pliant demo's push: sideways (+y, in the plane of the paths), mid-trajectory.
PLIANT_PUSH = Push(start=0.9, duration=0.7, force=(0.0, 8.0, 0.0))
DEMO_MOTIONS = (Motion('circle', 'circle'), Motion('figure-eight', 'figure-eight'))
PLIANT_MOTIONS = (Motion('circle, pliant', 'circle', 'pliant', PLIANT_PUSH),
                  Motion('figure-eight, pliant', 'figure-eight', 'pliant', PLIANT_PUSH),
                  Motion('circle, stiff', 'circle', 'velocity', PLIANT_PUSH))


def shape_path(shape: str, start: np.ndarray, speed: float, radius: float = 0.1,
               size: float = 0.12) -> tuple:
    """The timed waypoints of a circle of ``radius`` or a figure-eight of ``size`` [m]."""
    if shape == 'circle':
        return paths.circle(start, radius=radius, speed=speed)
    return paths.figure_eight(start, size=size, speed=speed)


def push_deviations(times: np.ndarray, errors: np.ndarray, push: Push) -> dict:
    """The hand's deviation from its reference during a push and after it [m].

    Args:
        times: since the trajectory's start [s], (N,).
        errors: |reference − hand| [m] at those times, (N,).
        push: the push.

    Returns:
        ``pushed``: the largest deviation from the push's start until ``RECOVERY_S`` after its
        release (0 if none was measured then); ``end``: the last one (the arm come back).
    """
    during = errors[(times >= push.start) & (times < push.end + RECOVERY_S)]
    return dict(pushed=float(during.max()) if len(during) else 0.0,
                end=float(errors[-1]) if len(errors) else 0.0)


class ModeSwitch:
    """Sets arm_sim's ``control_mode`` through its parameter service, and waits for it.

    Args:
        node: the rclpy node to call from.
        executor: an executor that spins ``node``.
    """

    def __init__(self, node, executor):
        from rclpy.parameter_client import AsyncParameterClient

        self._client = AsyncParameterClient(node, 'arm_sim')
        self._executor = executor
        self.mode: Optional[str] = None   # the last one set

    def set(self, mode: str, timeout_s: float = 30.0) -> None:
        """Switch arm_sim to ``mode`` (it applies at its next physics step).

        Raises:
            SimulationError: if arm_sim does not answer in time or refuses.
        """
        from rclpy.parameter import Parameter

        from trajectory_ik.core import SimulationError

        if mode == self.mode:
            return
        if not self._client.wait_for_services(timeout_sec=timeout_s):
            raise SimulationError("arm_sim's parameter service did not come up")
        future = self._client.set_parameters([Parameter('control_mode', value=mode)])
        self._executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        results = future.result().results if future.done() else None
        if not results or not results[0].successful:
            reason = results[0].reason if results else 'no answer'
            raise SimulationError(f'arm_sim did not switch to {mode} mode: {reason}')
        self.mode = mode
