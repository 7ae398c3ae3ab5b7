"""A device agent: one process that adapts one driver to the bus.

Each agent (`devices.tracker`, `devices.robot`, `devices.plc`, `devices.module`) publishes
its device's state, answers its commands through `cell.bus.Bus.serve_command` (each verb
on a worker thread of its own, never on zenoh's dispatch thread), follows the cell's
e-stop and holds a liveliness token. The driver behind it is an interface
(``devices/<kind>/driver.py``); the simulated device is one implementation
(``sim_driver.py``), and a real protocol driver (RSI/EGM, emScon, ADS) slots in beside it
without touching the agent.

Lifecycle: `start` declares the commands and streams, starts the driver, and declares the
liveliness token last, so that whoever sees the token can command the agent at once;
`close` stops the driver's threads, and the bus then undeclares everything.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

from pydantic import BaseModel

from cell.bus import EVENT, Bus, BusClosedError, CommandContext, CommandError, DeadlineError
from cell.protocol import DeviceEvent, DeviceId, ErrorCode, EStop

__all__ = ["Agent", "DriverError", "EventSink", "driver_thread"]

log = logging.getLogger(__name__)


class DriverError(RuntimeError):
    """A driver refused or failed a request; ``code`` is a `cell.protocol.ErrorCode` value.

    The agent answers the command with ``reply_err`` carrying this code and reason.
    """

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(f"{code}: {reason}")
        self.code, self.reason = str(code), reason


EventSink = Callable[[str, str], None]
"""How a driver tells its agent something for the operator's log: ``(level, text)`` with
level ``info``, ``warning`` or ``fault``. A ``fault`` means the driver has failed and can
no longer serve the device: the agent exits, so that its liveliness token vanishes."""


def driver_thread(target: Callable[[], None], name: str, on_event: EventSink) -> threading.Thread:
    """Start a driver's own daemon thread; if ``target`` raises, report the driver failed."""

    def run() -> None:
        try:
            target()
        except Exception as exc:
            log.exception("%s failed", name)
            on_event("fault", f"{name} failed: {type(exc).__name__}: {exc}")

    thread = threading.Thread(target=run, name=name, daemon=True)
    thread.start()
    return thread


class Agent:
    """Base of the device agents: lifecycle, commands, events, the e-stop, threads."""

    kind: ClassVar[str]

    def __init__(self, bus: Bus, device: DeviceId) -> None:
        if device.kind != self.kind:
            raise ValueError(f"a {self.kind} agent cannot serve {device}")
        self.bus = bus
        self.device = device
        self.keys = bus.keys
        self.stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._estop_active = False
        self.failed = threading.Event()
        self.failure = ""

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Open the driver, serve the commands, follow the e-stop, then declare liveliness."""
        self._open()
        estop = self.bus.queue(self.keys.estop(), EStop, capacity=100)
        self.thread(lambda: self._follow_estop(estop), "estop")
        self.bus.declare_alive(self.device)

    def _open(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        """Close the driver (subclasses)."""

    def close(self) -> None:
        """Stop the threads and the driver; the bus undeclares the rest when it closes."""
        self.stopping.set()
        try:
            self._close()
        finally:
            for thread in self._threads:
                if thread is not threading.current_thread():
                    thread.join(2.0)

    # -- helpers for the kinds --------------------------------------------------------------
    def thread(self, target: Callable[[], None], name: str) -> threading.Thread:
        """Run ``target`` on a daemon thread; an exception is logged and ends only that thread."""

        def run() -> None:
            try:
                target()
            except BusClosedError:
                pass
            except Exception:
                if not self.stopping.is_set():
                    log.exception("%s: thread %s failed", self.device, name)

        thread = threading.Thread(target=run, name=f"{self.device} {name}", daemon=True)
        self._threads.append(thread)
        thread.start()
        return thread

    def serve(self, verb: str, handler: Callable[[Any, CommandContext], BaseModel]) -> None:
        """Serve a command of `cell.protocol.COMMANDS`; a `DriverError` becomes ``reply_err``."""

        def guarded(request: Any, context: CommandContext) -> BaseModel:
            try:
                return handler(request, context)
            except DriverError as exc:
                raise CommandError(exc.code, exc.reason) from None

        self.bus.serve_command(self.device, verb, guarded)

    def driver_event(self, level: str, text: str) -> None:
        """The driver's `EventSink`: log it; a ``fault`` ends the agent (it has failed)."""
        self.event(text, level, "driver_fault" if level == "fault" else "")
        if level == "fault":
            self.failure = text
            self.failed.set()

    def event(self, text: str, level: str = "info", code: str = "") -> None:
        """Publish a `DeviceEvent` for the operator's log."""
        with contextlib.suppress(Exception):
            message = DeviceEvent(t_s=time.monotonic(), level=level, code=code, text=text)
            self.bus.put(self.keys.event(self.device), message, EVENT)

    @property
    def estop_active(self) -> bool:
        return self._estop_active

    def refuse_during_estop(self, what: str) -> None:
        if self._estop_active:
            raise DriverError(
                ErrorCode.ESTOP, f"{what} refused: the cell's e-stop is active; clear it first"
            )

    def on_estop(self, estop: EStop) -> None:
        """The cell's e-stop was raised or cleared (subclasses stop motion)."""

    def _follow_estop(self, estop_queue: Any) -> None:
        while not self.stopping.is_set():
            try:
                estop: EStop = estop_queue.get(0.25)
            except DeadlineError:
                continue
            if estop.active != self._estop_active:
                self._estop_active = estop.active
                self.on_estop(estop)
