"""Commands a Franka accepts: every velocity command within the velocity, acceleration and jerk.

A Franka's 1 kHz loop rejects any command whose velocity, acceleration or jerk (its finite
differences period to period) exceeds the arm's limits, and stops. With ``max_joint_jerk`` set,
:class:`CommandRate` is the last thing every command passes on its way out: a tick's (whatever
made it: a start, a switch of reference, a resync, new settings), a stop's when joint states go
stale, and the ramp to zero at shutdown (:meth:`CommandRate.halt`, within
:meth:`CommandRate.stop_time`). Each joint's command moves toward the wanted one with its
acceleration within ``max_joint_acceleration``, changing by at most ``max_joint_jerk·Δt`` a
period, and never so fast that braking at the jerk limit would carry it past the velocity
limit (the compiled :func:`~.kernels.tick.limit_command_rate`). Joint position limits come
first: a command is still cut where one period of it would pass one.

With ``max_joint_jerk`` 0 (the default) commands pass as they are, and a stop is a zero.

Units: rad/s, rad/s², rad/s³ (m for prismatic joints).
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.tick import limit_command_rate


class CommandRate:
    """The last command sent and its acceleration, and the limits the next must keep.

    Args:
        dof: the number of joints.
        dt: the command period Δt [s].
        velocity_limits: per joint [rad/s].

    Attributes:
        command: the last command sent [rad/s]; acceleration: its change per second [rad/s²].
        max_acceleration: [rad/s²]; max_jerk: per joint [rad/s³] (0: off).
        active: whether a jerk limit is set for any joint.
    """

    def __init__(self, dof: int, dt: float, velocity_limits: np.ndarray):
        self.dt = dt
        self._velocity_limits = np.ascontiguousarray(velocity_limits, dtype=float)
        self.command = np.zeros(dof)
        self.acceleration = np.zeros(dof)
        self.max_acceleration = math.inf
        self.max_jerk = np.zeros(dof)
        self.active = False

    def configure(self, max_acceleration: float, max_jerk) -> None:
        """The limits from now on: one jerk [rad/s³] for all joints or one per joint."""
        self.max_acceleration = float(max_acceleration)
        jerk = np.asarray(max_jerk, dtype=float).reshape(-1)
        self.max_jerk = np.array(np.broadcast_to(jerk, self.command.shape), dtype=float)
        self.active = bool(np.any(self.max_jerk > 0.0))

    def limit(self, command: np.ndarray) -> np.ndarray:
        """``command`` brought within the limits from the last one, noted as sent (in place)."""
        limit_command_rate(command, self.command, self.acceleration, self.dt,
                           self._velocity_limits, self.max_acceleration, self.max_jerk)
        return command

    def halt(self) -> np.ndarray:
        """The next command of a stop: toward zero within the limits (zero when they are off)."""
        return self.limit(np.zeros_like(self.command))

    @property
    def at_rest(self) -> bool:
        """Whether the last command is zero (and, with a jerk limit, its acceleration too)."""
        return not (np.any(self.command) or (self.active and np.any(self.acceleration)))

    def stop_time(self) -> float:
        """How long, at most, a stop from the last command takes [s].

        Per joint, |a|/J to bring the acceleration to zero, then |v|/A + A/J to brake at the
        acceleration limit with jerk-limited ends (one period more for the rounding).
        """
        if not self.active:
            return self.dt
        jerk = np.where(self.max_jerk > 0.0, self.max_jerk, np.inf)
        accel = self.max_acceleration
        times = (np.abs(self.acceleration) / jerk + np.abs(self.command) / accel
                 + accel / jerk + self.dt)
        return float(np.max(times))

    def reset(self) -> None:
        """Take the arm as at rest, its last command zero."""
        self.command[:] = 0.0
        self.acceleration[:] = 0.0
