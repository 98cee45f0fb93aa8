"""How healthy the control loop is over the last second, as a Franka-style user needs to see it.

A robot that drops a loop after a run of missed packets (Franka's FCI) needs its users to see
a loop that is about to be dropped: :class:`LoopHealth` keeps, over the last second of the
controller's own clock, the periods between the commands it sent, the periods it missed, and
how old the joint states were when they were used; :meth:`LoopHealth.figures` is what
``/diagnostics`` shows of it, with the loop's measured delay and lag beside it, and
:meth:`LoopHealth.warning` says once when the missed share first passes :data:`MISSED_SHARE`.

ROS-free. Units: seconds (milliseconds in the figures).
"""
from __future__ import annotations

from collections import deque
import math
from typing import Dict, Optional

import numpy as np

#: The window the figures are over [s].
WINDOW_S = 1.0
#: Warn when more than this share of the periods in the window were missed.
MISSED_SHARE = 0.01
#: A period this many times the control period or longer counts the ones it skipped.
MISSED_AFTER = 1.5


def skipped_periods(gap: float, period: float) -> int:
    """The control periods a gap of ``gap`` [s] between two ticks or commands skipped."""
    return int(round(gap / period)) - 1 if gap >= MISSED_AFTER * period else 0


class LoopHealth:
    """The last second of the loop (see the module docstring).

    Args:
        period: the control period Δt [s].
    """

    def __init__(self, period: float):
        self.period = period
        self._sent: deque = deque()      # (time, period since the last command, state age)
        self._last: Optional[float] = None
        self._warned = False

    def commanded(self, now: float, state_age: float) -> None:
        """A command went out at ``now`` [s, the controller's clock].

        It came from a state that was ``state_age`` [s] old (now minus its stamp).
        """
        last, self._last = self._last, now
        if last is None or now <= last:    # the first, or the clock went back (a new run)
            self._sent.clear()
            return
        sent = self._sent
        sent.append((now, now - last, state_age))
        while sent and sent[0][0] < now - WINDOW_S:
            sent.popleft()

    def missed(self) -> int:
        """Periods missed in the window: each long period counts those it skipped."""
        return sum(skipped_periods(gap, self.period) for _, gap, _ in self._sent)

    def missed_share(self) -> float:
        """Missed periods as a share of all the periods of the window (0 with none)."""
        missed = self.missed()
        return missed / (len(self._sent) + missed) if self._sent else 0.0

    def figures(self, estimate=None, lead: float = 0.0) -> Dict[str, str]:
        """The /diagnostics key-values.

        The periods, misses and state ages over the window; the measured delay and lag
        (``estimate``, a ResponseEstimate or None) and the lead in use.
        """
        def ms(value: float) -> str:
            return f'{1e3 * value:.3f}' if math.isfinite(value) else ''
        gaps = np.array([gap for _, gap, _ in self._sent])
        ages = np.array([age for _, _, age in self._sent])
        return {
            'command_period_p99_ms': ms(float(np.percentile(gaps, 99))) if len(gaps) else '',
            'command_period_max_ms': ms(float(gaps.max())) if len(gaps) else '',
            'missed_periods_last_s': str(self.missed()),
            'state_age_ms': ms(float(ages[-1])) if len(ages) else '',
            'state_age_max_ms': ms(float(ages.max())) if len(ages) else '',
            'measured_delay_ms': '' if estimate is None else ms(estimate.delay),
            'measured_lag_ms': '' if estimate is None else ms(estimate.time_constant),
            # Each joint's, where the joints were found to lag differently.
            'measured_joint_lags_ms': '' if estimate is None else ', '.join(
                ms(lag) for lag in estimate.time_constants),
            'lead_ms': ms(lead)}

    def warning(self) -> Optional[str]:
        """The warning to log, once: the first time the missed share passes the threshold."""
        if self._warned or self.missed_share() <= MISSED_SHARE:
            return None
        self._warned = True
        gaps = [gap for _, gap, _ in self._sent]
        return (f'the control loop missed {self.missed()} of its periods in the last second '
                f'({100 * self.missed_share():.1f} %, the longest {1e3 * max(gaps):.1f} ms): a '
                'robot that stops after missed commands (a Franka) would stop now')
