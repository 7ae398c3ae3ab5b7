"""Whether this process was frozen: a gap in the threads that keep time for the controller.

A controller stopped by SIGSTOP (or a debugger, or starved on an overloaded machine) finds
every device's state old when it runs again. That is its own pause, not the devices'. The
threads that run on a short period (the lease's heartbeat, the fault monitor) `tick`;
a gap of more than `FROZEN_S` between ticks is a freeze, and `frozen_for` tells the
device clients so, so that they name the controller, not the tracker (issue 15).
"""

from __future__ import annotations

import threading

__all__ = ["FROZEN_S", "Wakefulness", "awake"]

FROZEN_S = 0.5
"""A gap between ticks longer than this is a freeze (the tickers run every 50 ms)."""


class Wakefulness:
    """The process's own ticks; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: float | None = None
        self._gap: tuple[float, float] | None = None  # length, when it ended
        self._tickers = 0
        self._untold: float | None = None  # a freeze nobody has reported yet

    def started(self) -> None:
        """A ticking thread starts (the gaps count only while one runs)."""
        with self._lock:
            self._tickers += 1

    def stopped(self) -> None:
        with self._lock:
            self._tickers = max(self._tickers - 1, 0)
            if self._tickers == 0:
                self._last = None

    def tick(self, now: float) -> float | None:
        """A regular thread ran at ``now``; the length of the freeze that just ended, if any."""
        with self._lock:
            last, self._last = self._last, max(now, self._last or now)
            if last is not None and now - last > FROZEN_S:
                self._gap = (now - last, now)
                self._untold = now - last
                return now - last
            return None

    def take_freeze(self) -> float | None:
        """The length of a freeze not reported yet (once), or None."""
        with self._lock:
            untold, self._untold = self._untold, None
            return untold

    def frozen_for(self, now: float, within_s: float) -> float | None:
        """How long the process was frozen, if it is waking now (the tickers have not run
        yet) or woke less than ``within_s`` ago; None otherwise, or when nothing ticks."""
        with self._lock:
            if self._last is None or self._tickers == 0:
                return None
            if now - self._last > FROZEN_S:
                return now - self._last
            if self._gap is not None and now - self._gap[1] <= within_s:
                return self._gap[0]
            return None


awake = Wakefulness()
"""This process's."""
