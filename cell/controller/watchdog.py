"""The run's watchdog: a fault from outside the task becomes a controlled stop and a reason.

Device clients report a vanished, stalled or e-stopped device off zenoh's threads
(`CellClients.on_fault`); the operator's Ctrl-C arrives on the main thread. Either way the
watchdog stops the robot at once (`Robot.stop`, a controlled stop on the path), wakes any
wait of the controller, and holds the first reason, so that the running task stops with
it instead of finishing its step. The watchdogs inside a task (a stale measurement, a
deadline, divergence, the iteration limit, an interlock refusal) raise in the task itself
and end in the same controlled stop through `TaskHandler.terminate`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from cell.clients import DeviceError, EStopActive
from cell.controller.errors import AbortError

log = logging.getLogger(__name__)


class Watchdog:
    """Holds the first outside fault or abort of a run; `check` raises it in the task."""

    def __init__(self, stop_robot: Callable[[], None]) -> None:
        self._stop_robot = stop_robot
        self.interrupt = threading.Event()
        self._lock = threading.Lock()
        self._fault: DeviceError | None = None
        self._abort: str | None = None
        self._listeners: list[Callable[[DeviceError], None]] = []

    def on_fault(self, listener: Callable[[DeviceError], None]) -> None:
        """Called with every device fault (the journal and the events listen here)."""
        self._listeners.append(listener)

    def device_fault(self, error: DeviceError) -> None:
        """A device vanished, stalled or the e-stop is active: stop, and remember why."""
        with self._lock:
            first = self._fault is None
            outranks = isinstance(error, EStopActive) and not isinstance(self._fault, EStopActive)
            if first or outranks:
                self._fault = error  # the e-stop outranks the stall it often follows
        if first:
            self._stop(f"{error}")  # before the journal's commit
        for listener in self._listeners:
            try:
                listener(error)
            except Exception:
                log.exception("fault listener failed for %s", error)

    def abort(self, reason: str) -> None:
        """The operator stops the run (Ctrl-C)."""
        with self._lock:
            first = self._abort is None
            if first:
                self._abort = reason
        if first:
            self._stop(reason)

    def _stop(self, why: str) -> None:
        self.interrupt.set()
        try:
            self._stop_robot()
        except Exception as exc:  # a lost robot cannot be stopped through its agent
            log.warning("could not stop the robot after %s: %s", why, exc)

    @property
    def fault(self) -> DeviceError | None:
        """The device fault reported from outside the task: the first, or the e-stop."""
        return self._fault

    @property
    def aborted(self) -> bool:
        """Stopped by the operator or the e-stop, rather than by a fault."""
        return self._abort is not None or isinstance(self._fault, EStopActive)

    def reason(self) -> str | None:
        """Why the run must stop, or None while it may go on."""
        if self._abort is not None:
            return self._abort
        if self._fault is not None:
            return str(self._fault)
        return None

    def check(self) -> None:
        """Raise the pending abort (`AbortError`) or device fault, if there is one."""
        if self._abort is not None:
            raise AbortError(self._abort)
        if self._fault is not None:
            raise self._fault
