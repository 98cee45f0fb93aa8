"""Lock-step with the controllers: one physics step once every driven group has answered.

In lock-step the simulator publishes a joint state and waits: each command group's controller
answers that state with a velocity command (and, for pliant tracking, a joint reference
stamped for the end of the coming step), and the simulator takes one step when every group
that is being driven has answered. Deterministic whatever the machine's load.

The rules, per group (a group is *driven* once it sent a command or a reference, until it has
been silent for ``silence_s``: a controller that stopped is not waited for forever):

* velocity mode: the group has answered when its command came;
* pliant mode: when its reference came, or its command if it never sent a reference (a
  controller that publishes no reference still keeps the loop going, holding still). A step
  taken on a reference before the command of the same tick came marks that command as owed:
  when it comes it is the late partner of a step already taken, not an answer to the next
  state, so that a command and a reference of one tick never make two steps.

ROS-free: the node says what came and when, and steps when told to.
"""
from __future__ import annotations

import math
import time
from typing import Optional

#: Re-offer the state this often until the first command comes (start-up handshake) [s].
HANDSHAKE_PERIOD_S = 0.1
#: A group silent this long is no longer waited for; the state is then offered again [s].
SILENCE_S = 1.0


class LockstepHandshake:
    """Which groups answered the state last published, and whether to step.

    Args:
        group_count: the number of command groups.
        silence_s: how long a group may be silent and still be waited for [s].
    """

    def __init__(self, group_count: int, silence_s: float = SILENCE_S):
        self._count = group_count
        self._silence_s = silence_s
        self._ever_referenced = [False] * group_count
        self._last_input = [-math.inf] * group_count      # monotonic time [s]
        self.reset()

    def reset(self) -> None:
        """Forget the answers (after a reset: the next state starts a new exchange)."""
        n = self._count
        self._command_seen = [False] * n
        self._reference_seen = [False] * n
        self._command_owed = [False] * n

    def _now(self, now: Optional[float]) -> float:
        return time.monotonic() if now is None else now

    def command(self, group: int, mode: str, now: Optional[float] = None) -> bool:
        """A command of ``group`` came; return whether to step now (in control ``mode``)."""
        self._last_input[group] = self._now(now)
        if self._command_owed[group]:       # the late partner of a step taken on a reference
            self._command_owed[group] = False
            return False
        self._command_seen[group] = True
        return self.ready(mode, now)

    def reference(self, group: int, mode: str, now: Optional[float] = None) -> bool:
        """A reference of ``group`` for the end of the coming step came; step now?"""
        self._last_input[group] = self._now(now)
        self._reference_seen[group] = True
        self._ever_referenced[group] = True
        return self.ready(mode, now)

    def _answered(self, group: int, mode: str) -> bool:
        if mode == 'velocity':
            return self._command_seen[group]
        return self._reference_seen[group] or (self._command_seen[group]
                                               and not self._ever_referenced[group])

    def ready(self, mode: str, now: Optional[float] = None) -> bool:
        """Whether every driven group has answered, and one at least (then: step)."""
        now = self._now(now)
        driven = [g for g in range(self._count) if now - self._last_input[g] <= self._silence_s]
        return bool(driven) and all(self._answered(g, mode) for g in driven)

    def stepped(self, mode: str) -> None:
        """The step was taken: the answers are used up; owed commands noted (pliant)."""
        for g in range(self._count):
            if mode == 'pliant' and self._reference_seen[g] and not self._command_seen[g]:
                self._command_owed[g] = True
            self._command_seen[g] = self._reference_seen[g] = False

    def offer_due(self, silent: float) -> bool:
        """Whether to publish the present state again, ``silent`` s after the last answer.

        At start-up until an answer comes, and after a long silence (a controller that
        restarted); never sooner: a working controller must not answer twice.
        """
        started = any(t > -math.inf for t in self._last_input)
        return silent > self._silence_s or (not started and silent > HANDSHAKE_PERIOD_S)

    def silence(self, now: Optional[float] = None) -> float:
        """Seconds since the last command or reference of any group (inf before the first)."""
        return self._now(now) - max(self._last_input)
