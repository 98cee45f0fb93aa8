"""The joint references pliant tracking follows: stamped θ and ω, evaluated at the step's time.

The controller publishes its virtual trajectory θ_{n+1}, ω_{n+1}, stamped with the time they
are for. In lock-step each physics step has its reference, stamped for the end of the step.
In real time the simulator and the controller tick on two unsynchronised clocks: a step may
see no new reference, or two. So the simulator does not use "the last one received": each step
evaluates the reference at its own end time τ from the stamped samples, by the cubic Hermite
curve through the last two (θ and ω at both ends) when τ lies between their stamps, and by
extrapolation with the latest ω and acceleration when τ is past the latest (the acceleration,
from consecutive samples, is fed forward too, bounded). Stamps are read in the clock they are
closest to: simulated time (lock-step, or a controller on ``use_sim_time``) or the wall clock
(a controller in real time).

:class:`PliantFollower` keeps that per command group and decides, each step, whether a group
follows its reference or holds still where its target last was: a group holds when its
reference is stale (none for ``command_timeout``, wall time), and does not follow a reference
further than :data:`REFERENCE_JUMP_RAD` from the arm (a controller that has not yet noticed a
reset). ROS-free.

Units: radians, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from trajectory_ik.sim.command_groups import CommandGroup

#: A reference further than this from the arm is not followed [rad].
REFERENCE_JUMP_RAD = 0.5
#: The acceleration fed forward is at most this many times each joint's velocity limit per
#: second: a jump in ω is not a real acceleration.
MAX_ACCELERATION_PER_VELOCITY_LIMIT = 50.0
#: Consecutive references further apart than this are not interpolated or differentiated [s].
MAX_REFERENCE_GAP_S = 0.1
#: Where the URDF gives no velocity limit, the bound of the acceleration uses this [rad/s].
UNLIMITED_VELOCITY = 1e3


@dataclass(frozen=True)
class Sample:
    """One reference: the target θ [rad] and ω [rad/s] for the time ``stamp`` [s]."""

    stamp: float
    theta: np.ndarray
    omega: np.ndarray


class ReferenceTrack:
    """The last two references of one group, evaluated at any time.

    Args:
        acceleration_bound: the largest acceleration fed forward per joint [rad/s²].
    """

    def __init__(self, acceleration_bound: np.ndarray):
        self._bound = acceleration_bound
        self.previous: Optional[Sample] = None
        self.latest: Optional[Sample] = None
        self._acceleration = np.zeros_like(acceleration_bound)

    def clear(self) -> None:
        """Forget the references."""
        self.previous = self.latest = None

    def add(self, sample: Sample) -> None:
        """Take a new reference; one that goes back in time replaces the others."""
        latest = self.latest
        if latest is not None and 0.0 < sample.stamp - latest.stamp <= MAX_REFERENCE_GAP_S \
                and np.abs(sample.theta - latest.theta).max() < REFERENCE_JUMP_RAD:
            self.previous = latest
            gap = sample.stamp - latest.stamp
            self._acceleration = np.clip((sample.omega - latest.omega) / gap, -self._bound,
                                         self._bound)
        else:
            self.previous = None
            self._acceleration = np.zeros_like(self._bound)
        self.latest = sample

    def at(self, tau: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, ω and the acceleration of the reference at time ``tau`` [s].

        Raises:
            ValueError: if there is no reference.
        """
        latest, previous = self.latest, self.previous
        if latest is None:
            raise ValueError('no reference to evaluate')
        a = self._acceleration
        if previous is not None and previous.stamp <= tau < latest.stamp:
            return (*_hermite(previous, latest, tau), a)
        start = latest if previous is None or tau >= latest.stamp else previous
        h = tau - start.stamp
        return start.theta + h * start.omega + 0.5 * h * h * a, start.omega + h * a, a


def _hermite(first: Sample, second: Sample, tau: float) -> Tuple[np.ndarray, np.ndarray]:
    """The cubic through (θ, ω) at both stamps, and its derivative, at ``tau``."""
    span = second.stamp - first.stamp
    s = (tau - first.stamp) / span
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    theta = (h00 * first.theta + h10 * span * first.omega + h01 * second.theta
             + h11 * span * second.omega)
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    omega = ((d00 * first.theta + d01 * second.theta) / span + d10 * first.omega
             + d11 * second.omega)
    return theta, omega


class PliantFollower:
    """Per command group: follow the reference, or hold still (see the module docstring).

    Args:
        groups: the command groups, in command order.
        velocity_limits: every controlled joint's speed limit [rad/s], command order.
        positions: where each group holds until it follows a reference [rad].

    Attributes:
        following: per group, whether it follows its reference (not holding).
    """

    def __init__(self, groups: Sequence[CommandGroup], velocity_limits: np.ndarray,
                 positions: np.ndarray):
        self.groups = list(groups)
        limits = np.where(np.isfinite(velocity_limits), velocity_limits, UNLIMITED_VELOCITY)
        bound = MAX_ACCELERATION_PER_VELOCITY_LIMIT * limits
        self._tracks = [ReferenceTrack(bound[g.start:g.stop]) for g in self.groups]
        self._received = [-math.inf] * len(self.groups)      # monotonic time [s]
        self._in_sim_time = [True] * len(self.groups)
        self.following = [False] * len(self.groups)
        self._hold = np.array(positions, dtype=float)

    def take(self, group: int, stamp: float, theta: np.ndarray, omega: np.ndarray, *,
             sim_time: float, wall_time: float, now: float) -> None:
        """Take a reference for one group.

        Args:
            group: the group's index.
            stamp: the time the reference is for [s].
            theta: the target positions [rad], in the group's joint order.
            omega: the target velocities [rad/s], in the group's joint order.
            sim_time: the simulation's time now [s].
            wall_time: the wall clock's (system) time now [s].
            now: the monotonic time of receipt [s].
        """
        self._in_sim_time[group] = abs(stamp - sim_time) <= abs(stamp - wall_time)
        self._tracks[group].add(Sample(stamp, np.array(theta, dtype=float),
                                       np.array(omega, dtype=float)))
        self._received[group] = now

    def hold(self, positions: np.ndarray) -> None:
        """Every group holds at ``positions`` and forgets its references (reset, mode switch)."""
        self._hold = np.array(positions, dtype=float)
        for g in range(len(self.groups)):
            self._tracks[g].clear()
            self._received[g] = -math.inf
            self.following[g] = False

    def targets(self, *, sim_time: float, wall_time: float, positions: np.ndarray,
                now: float, timeout: Optional[float]) -> tuple:
        """θ, ω and acceleration for the step ending at ``sim_time`` / ``wall_time``.

        Args:
            sim_time, wall_time: the end of the coming step, in simulated and wall time [s].
            positions: the arm's joint positions now (for the jump check) [rad].
            now: monotonic time [s].
            timeout: a reference older than this (wall time) is stale [s]; None: never
                (lock-step).

        Returns:
            ``(theta, omega, acceleration, notes)``, command order; notes: what changed, as
            ``(kind, sentence)``: ``'following'`` (a group took up its reference), ``'stale'``
            (it went stale: holding) and ``'far'`` (a first reference too far: not taken).
        """
        theta, omega = self._hold.copy(), np.zeros_like(self._hold)
        acceleration = np.zeros_like(self._hold)
        notes: List[Tuple[str, str]] = []
        for g, group in enumerate(self.groups):
            part = slice(group.start, group.stop)
            track = self._tracks[g]
            fresh = track.latest is not None and (timeout is None
                                                  or now - self._received[g] <= timeout)
            tau = sim_time if self._in_sim_time[g] else wall_time
            if fresh:
                target = track.at(tau)
                jump = float(np.abs(target[0] - positions[part]).max())
                if jump > REFERENCE_JUMP_RAD:
                    notes.append(('far', f"joint reference of '{group.name}' ignored: "
                                  f'{jump:.2f} rad from the arm (a controller not yet '
                                  'resynchronised?); holding still'))
                    track.clear()
                    self.following[g] = False
                    continue
                if not self.following[g]:
                    self.following[g] = True
                    notes.append(('following',
                                  f"pliant: '{group.name}' follows its joint reference"))
                theta[part], omega[part], acceleration[part] = target
                self._hold[part] = target[0]
            elif self.following[g]:
                notes.append(('stale', f"pliant: no fresh joint reference for '{group.name}'; "
                              'holding still'))
                self.following[g] = False
        return theta, omega, acceleration, notes
