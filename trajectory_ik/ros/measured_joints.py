"""The measured joints a controller ticks from, and when to restart from them.

ROS-free: fed with decoded joint states (positions in command order and their stamps), it
keeps the latest, says when they went stale, and notes when the arm must be taken up again
from where it is (a simulator reset, a restarted simulator, somebody moving the arm).
"""
from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np

#: Measured joints this far from θ_n mean the arm was reset or moved by someone else [rad].
RESYNC_JOINT_JUMP_RAD = 0.5
#: Stamps this far back in time mean a simulator reset, not a late message [s].
RESYNC_TIME_JUMP_S = 0.5


class MeasuredJoints:
    """The latest good measurement q_n with its stamp, and why to resynchronise, if so.

    Args:
        timeout: measurements older than this (wall time) are stale [s].
        lockstep: stamps are simulation time and every state is answered (no reordering).

    Attributes:
        q: the latest measured positions (command order) or None before the first.
        stamp: its header stamp [s].
        received: when it came (monotonic clock) [s].
        resync_reason: why the controller must restart from q (None: it need not).
    """

    def __init__(self, timeout: float, lockstep: bool = False):
        self.timeout = timeout
        self.lockstep = lockstep
        self.q: Optional[np.ndarray] = None
        self.stamp: Optional[float] = None
        self.received = -math.inf
        self.resync_reason: Optional[str] = None

    def take(self, q: np.ndarray, stamp: float, theta: Optional[np.ndarray]) -> Optional[str]:
        """Use a measurement; return why it is rejected, or None if it was taken.

        Args:
            q: measured positions, command order.
            stamp: their stamp [s].
            theta: the controller's θ_n, if it has one (a big jump from it means a reset).
        """
        if not np.isfinite(q).all():
            return 'joint state ignored: non-finite positions'
        last = self.stamp
        if not self.lockstep and stamp > 0.0 and last and stamp < last:
            if last - stamp < RESYNC_TIME_JUMP_S:
                return 'joint state ignored: older than the last one'
            self.resync_reason = 'joint state time went backwards'
        if theta is not None and self.resync_reason is None:
            jump = float(np.abs(q - theta).max())
            if jump > RESYNC_JOINT_JUMP_RAD:
                self.resync_reason = f'the measured joints jumped {jump:.2f} rad'
        self.q = q
        self.stamp = stamp
        self.received = time.monotonic()
        return None

    def take_resync_reason(self, *, fault: bool = False, stale: bool = False) -> Optional[str]:
        """Why the controller must restart from q now (None: it need not); the reason is cleared.

        Args:
            fault: the controller stopped for an internal error.
            stale: it stopped for stale joint states (off lock-step the arm may have moved
                meanwhile; in lock-step it cannot have).
        """
        reason, self.resync_reason = self.resync_reason, None
        if fault or (stale and not self.lockstep):
            return reason or 'joint states are back'
        return reason

    def stale(self, now: Optional[float] = None) -> bool:
        """Whether the latest measurement is older than the timeout (monotonic ``now``)."""
        return (time.monotonic() if now is None else now) - self.received > self.timeout

    def silence(self) -> float:
        """Seconds since the latest measurement came (monotonic clock)."""
        return time.monotonic() - self.received
