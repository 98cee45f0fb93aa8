"""Warnings that repeat at most every few seconds per kind, and the latest kept for reports.

:meth:`ThrottledWarnings.guarded` also turns what an input callback raises into a warning, so
that no input, however odd, takes a node down.
"""
from __future__ import annotations

import collections
import math
import time
from typing import Callable

#: A kind of warning is logged at most once per this many seconds.
LOG_THROTTLE_S = 2.0


class ThrottledWarnings:
    """Log warnings at most every ``period`` seconds per kind; keep the latest texts.

    Args:
        logger: an rclpy logger.
        period: seconds between two log lines of one kind.
        keep: how many of the latest warnings :attr:`recent` holds.

    Attributes:
        recent: the latest warnings, logged or not (for /diagnostics), newest last.
    """

    def __init__(self, logger, period: float = LOG_THROTTLE_S, keep: int = 50):
        self._logger = logger
        self._period = period
        self._last: dict = {}
        self.recent = collections.deque(maxlen=keep)

    def warn(self, kind: str, text: str) -> None:
        """Keep ``text``; log it unless a warning of this ``kind`` was logged lately."""
        self.recent.append(text)
        now = time.monotonic()
        if now - self._last.get(kind, -math.inf) >= self._period:
            self._last[kind] = now
            self._logger.warning(text)

    def guarded(self, callback: Callable, what: str) -> Callable:
        """``callback`` wrapped: an exception it raises becomes an 'internal' warning.

        Args:
            callback: an input callback, taking one message.
            what: the input, for the warning ('joint state': "joint state ignored: ...").
        """
        def guarded(msg):
            try:
                callback(msg)
            except Exception as exc:  # a bug, or input nobody foresaw: drop it, say so
                self.warn('internal', f'{what} ignored: internal error {exc!r}')
        return guarded

    @property
    def latest(self) -> str:
        """The newest warning, or '' if there was none."""
        return self.recent[-1] if self.recent else ''
