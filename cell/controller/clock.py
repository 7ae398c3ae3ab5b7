"""The controller's time: waits that an abort cuts short, and a monotonic clock for the loop."""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic seconds and waiting. A simulated cell stepped in-process supplies its own."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    """``time.monotonic``; a wait returns early once ``interrupt`` is set (an abort)."""

    def __init__(self, interrupt: threading.Event | None = None) -> None:
        self._interrupt = interrupt if interrupt is not None else threading.Event()

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            self._interrupt.wait(seconds)
