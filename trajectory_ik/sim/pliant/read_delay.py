"""When the controller reads the state a step makes: the lead of a wall-clock pliant reference.

In real time a pliant arm is driven to the reference at the time the controller will *read*
the state of the step, not at the step's own time: the controller's tracking error compares
its reference at its tick with the newest state it has then, which is that much older. Stiff
velocity servos get the same for free, from their feedback on the measured joints (the arm
ends up leading by the measurement's age, so what the controller measures is on its
reference). The age is not one period: the simulator's and the controller's timers each keep
their own grid, so it is the phase between the two grids plus the transport time, anywhere
between about zero and a period and a half, and fixed for as long as both run. A lead of
the wrong size is a constant error of the hand's speed times the difference.

:class:`ReadDelay` measures it from what the simulator has anyway: when it started and
published each step, and the controller's references, stamped for its tick time plus its
period. From the stamps: the controller's period and tick times; so, for each reference, the
newest step whose state the controller had at its tick, and how long before the tick that
step started. The lead is the median of those ages over the recent references. A state is
taken to reach the controller :data:`STATE_TRANSIT_S` after its publication: the simulator
cannot see when it does, and a reference's transport is no measure of it (it includes the
controller's own tick before it publishes). ROS-free; times are wall-clock (system) seconds.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

#: References further apart than this are not consecutive ticks [s].
MAX_TICK_GAP_S = 0.1
#: How many recent steps, references and ages are kept.
STEPS_KEPT = 64
AGES_KEPT = 256
#: The lead is re-estimated after this many new ages (a median costs; the phase drifts slowly).
REESTIMATE_EVERY = 32
#: How long a state takes from the simulator to a waiting controller on one machine [s].
STATE_TRANSIT_S = 0.0001


class ReadDelay:
    """How long after a step starts the controller reads the state it makes.

    Args:
        default: the lead until there is an estimate [s] (one period of the simulator).

    Attributes:
        lead: the current estimate [s].
    """

    def __init__(self, default: float):
        self.default = float(default)
        self.lead = self.default
        self._step_starts = np.full(STEPS_KEPT, -math.inf)
        self._published = np.full(STEPS_KEPT, math.inf)
        self._next_step = 0
        self._periods = np.full(AGES_KEPT, np.nan)
        self._ages = np.full(AGES_KEPT, np.nan)
        self._next = 0
        self._period: Optional[float] = None
        self._last_stamp: Optional[float] = None

    def stepped(self, started: float, published: float) -> None:
        """A step started at ``started`` and its state was published at ``published`` [s]."""
        self._step_starts[self._next_step] = started
        self._published[self._next_step] = published
        self._next_step = (self._next_step + 1) % STEPS_KEPT

    def reference(self, stamp: float) -> None:
        """A reference stamped ``stamp`` arrived [s].

        The stamp is the controller's tick time plus its period (what the reference is for).
        """
        last, self._last_stamp = self._last_stamp, stamp
        if last is None or not 0.0 < stamp - last <= MAX_TICK_GAP_S:
            return
        k = self._next
        self._next = (k + 1) % AGES_KEPT
        self._periods[k] = stamp - last
        if self._period is None:
            self._period = stamp - last
        tick = stamp - self._period
        had = self._published <= tick - STATE_TRANSIT_S   # the states the controller had then
        self._ages[k] = tick - float(self._step_starts[had].max()) if had.any() else np.nan
        if self._next % REESTIMATE_EVERY == 0:
            self._period = float(np.nanmedian(self._periods))
            if not np.all(np.isnan(self._ages)):
                self.lead = float(np.nanmedian(self._ages))
