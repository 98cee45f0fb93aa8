"""Pacing the simulation by the wall clock: which steps are due now.

The simulator makes simulated time and keeps it in step with the wall clock at a real-time
factor (1.0: one simulated second per wall second; 0: as fast as it can). A timer calls it
about once per step; :meth:`Pacing.due` says how many steps to take then, catching up a little
after a late call and starting the schedule afresh when far behind (never spiralling). A
schedule starts half a period before the timer's call it starts at: its steps fall due midway
between the timer's calls, so a call a little early or late still takes exactly one step,
instead of none or two as when the two grids nearly coincide (a reset, any time).
"""
from __future__ import annotations

import time
from typing import Optional

#: At most this many steps are taken at once to catch up; further behind, the schedule restarts.
MAX_CATCH_UP = 10


class Pacing:
    """The wall-clock schedule of the steps.

    Args:
        time_step: Δt [s].
        real_time_factor: simulated seconds per wall second (0: as fast as possible).
        steps: the simulation's step count now.
    """

    def __init__(self, time_step: float, real_time_factor: float, steps: int = 0):
        self._dt = time_step
        self.restart(steps, real_time_factor)

    @property
    def timer_period(self) -> float:
        """The wall period [s] of the timer that drives the steps (0: as often as it can)."""
        return self._dt / self._rtf if self._rtf > 0.0 else 0.0

    def restart(self, steps: int, real_time_factor: Optional[float] = None,
                now: Optional[float] = None) -> None:
        """Start the schedule afresh at step count ``steps`` (after a reset or a change).

        Args:
            steps: the simulation's step count now.
            real_time_factor: a new factor (None: keep it).
            now: the monotonic time the schedule starts at [s] (default: half a period before
                the next call of :meth:`due`).
        """
        if real_time_factor is not None:
            self._rtf = float(real_time_factor)
        self._start = now
        self._steps_at_start = steps

    def due(self, steps: int, now: Optional[float] = None) -> int:
        """How many steps to take now, the simulation being at step count ``steps``."""
        if self._rtf <= 0.0:
            return 1
        now = time.monotonic() if now is None else now
        if self._start is None:
            self.restart(steps, now=now - 0.5 * self.timer_period)
        behind = int((now - self._start) * self._rtf / self._dt) - (steps - self._steps_at_start)
        if behind > MAX_CATCH_UP:
            self.restart(steps + MAX_CATCH_UP, now=now - 0.5 * self.timer_period)
        return max(0, min(behind, MAX_CATCH_UP))
