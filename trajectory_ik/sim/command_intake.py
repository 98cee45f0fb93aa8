"""Velocity commands of the command groups, checked, with their age.

Each group's controller sends its joints' velocities on its own topic; a group whose commands
stop coming (for ``command_timeout``, wall time) holds still while the others move, as
ros2_control's velocity controllers do when their commands go stale. ROS-free: the node hands
in the values it decoded and asks, every step, for the command to apply.
"""
from __future__ import annotations

import math
import time
from typing import List, Optional, Sequence

import numpy as np

from trajectory_ik.sim.command_groups import CommandGroup


class CommandIntake:
    """The latest velocity command of each group and when it came.

    Args:
        groups: the command groups, in the simulator's command order.

    Attributes:
        groups: as given.
    """

    def __init__(self, groups: Sequence[CommandGroup]):
        self.groups = list(groups)
        self._dof = sum(group.dof for group in self.groups)
        self.clear()

    def take(self, group: int, values: Sequence[float],
             now: Optional[float] = None) -> Optional[str]:
        """Take a command for group number ``group``; return why it is refused, or None.

        A refused command (wrong length, non-finite values) makes the group hold still: it
        replaces the last one, so that a controller sending garbage does not leave its arm
        moving on an old command.

        Args:
            group: the group's index in :attr:`groups`.
            values: the joint velocities [rad/s or m/s], in the group's joint order.
            now: monotonic time of receipt [s] (default: now).
        """
        spec = self.groups[group]
        command = np.array(values, dtype=float)
        error = None
        if command.shape != (spec.dof,) or not np.isfinite(command).all():
            error = (f'command ignored: need {spec.dof} finite values in the order '
                     f'{list(spec.joint_names)}, got {[float(v) for v in command.ravel()]}')
            command = None
        self._commands[group] = command
        self._received[group] = time.monotonic() if now is None else now
        return error

    def clear(self) -> None:
        """Forget every command (after a reset: hold still until new ones come)."""
        self._commands: List[Optional[np.ndarray]] = [None] * len(self.groups)
        self._received = [-math.inf] * len(self.groups)      # monotonic time [s]

    def ever_commanded(self, group: int) -> bool:
        """Whether group ``group`` has been sent a command (since the last :meth:`clear`)."""
        return self._received[group] > -math.inf

    def silence(self, group: int, now: Optional[float] = None) -> float:
        """Seconds since group ``group``'s last command came (inf: none yet)."""
        return (time.monotonic() if now is None else now) - self._received[group]

    def command(self, timeout: Optional[float], now: Optional[float] = None) -> np.ndarray:
        """The velocities to apply now, command order: each group's latest, or zero if stale.

        Args:
            timeout: a command older than this [s] is stale; None: commands never go stale
                (lock-step, where time is the simulator's).
            now: monotonic time [s] (default: now).
        """
        now = time.monotonic() if now is None else now
        omega = np.zeros(self._dof)
        for spec, command, received in zip(self.groups, self._commands, self._received):
            if command is not None and (timeout is None or now - received <= timeout):
                omega[spec.start:spec.stop] = command
        return omega
