"""The control timer's bookkeeping: periods it skipped, and the work it runs between ticks."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence


@dataclass
class PeriodicJob:
    """Work run every ``period`` [s] from the control timer, due next at ``due`` (monotonic)."""

    period: float
    due: float
    run: Callable


class ControlTimer:
    """Counts the control timer's periods, and those it skipped (a busy machine, a long tick).

    Args:
        period: the control period Δt [s].
        jobs: work to run right after a tick, at most one per period, so the slack before the
            next period absorbs it (on timers of their own they would make the next tick late).

    Attributes:
        ticks: timer callbacks so far.
        missed_periods: periods skipped so far.
    """

    def __init__(self, period: float, jobs: Sequence[PeriodicJob] = ()):
        self.period = period
        self.jobs = list(jobs)
        self.ticks = 0
        self.missed_periods = 0
        self._last: Optional[float] = None

    def count(self, now: float) -> None:
        """Count a timer callback at monotonic time ``now`` [s]."""
        if self._last is not None:
            late = (now - self._last) / self.period
            if late > 1.5:
                self.missed_periods += int(round(late)) - 1
        self._last = now
        self.ticks += 1

    def run_due_job(self, now: float) -> None:
        """Run the first job that is due (at most one: spread, not stacked)."""
        for job in self.jobs:
            if now >= job.due:
                job.due = job.due + job.period if job.due + job.period > now else now + job.period
                job.run()
                return
