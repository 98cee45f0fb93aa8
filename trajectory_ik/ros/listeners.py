"""Whether a node's topics have subscribers, looked up every so often.

Messages that cost to build (poses, the clock, the joint reference) go out only to listeners;
asking the graph costs too, so the answer is kept for :data:`LISTENERS_CHECK_S`.
"""
from __future__ import annotations

import math
import time
from typing import Optional, Sequence

#: How often a timer-driven node looks up who listens [s].
LISTENERS_CHECK_S = 0.1


class Listeners:
    """Whether each of some publishers has a subscriber, looked up at most every ``period``.

    Args:
        publishers: rclpy publishers (None: a topic not published, never listened to).
        period: seconds between two look-ups (0: at every call) [s].
    """

    def __init__(self, publishers: Sequence[Optional[object]],
                 period: float = LISTENERS_CHECK_S):
        self._publishers = tuple(publishers)
        self._period = period
        self._checked = -math.inf
        self._listening = (False,) * len(self._publishers)

    def __call__(self) -> tuple:
        """Whether each publisher has a subscriber, in the order given (as last looked up)."""
        now = time.monotonic()
        if now - self._checked >= self._period:
            self._checked = now
            self._listening = tuple(publisher is not None
                                    and publisher.get_subscription_count() > 0
                                    for publisher in self._publishers)
        return self._listening
