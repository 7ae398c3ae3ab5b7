"""A device agent: one process that adapts one driver to the bus.

Each agent (`devices.tracker`, `devices.robot`, `devices.plc`, `devices.module`) publishes
its device's state, answers its commands through `cell.bus.Bus.serve_command` (each verb
on a worker thread of its own, never on zenoh's dispatch thread), follows the cell's
e-stop and holds a liveliness token. The driver behind it is an interface
(``devices/<kind>/driver.py``); the simulated device is one implementation
(``sim_driver.py``), and a real protocol driver (RSI/EGM, emScon, ADS) slots in beside it
without touching the agent.

Lifecycle: `start` refuses to run if another agent already holds the device's liveliness
token, declares the commands and streams, starts the driver, and declares the liveliness
token last, so that whoever sees the token can command the agent at once; `close` stops
the driver's threads, and the bus then undeclares everything.

Supervision: every thread of an agent (its readers, its publishers, its driver's) is
critical. One that raises fails the agent, which then exits, so that its token vanishes
and the controller sees the device lost rather than a half-alive one: no safety function
hangs on a thread that died silently. The exception's text stays in the agent's log; the
event on the bus names the thread only.

The e-stop: every agent but the PLC follows the PLC's latched e-stop through a
`cell.safety.estop.EStopView`: active while the PLC's heartbeat is missing, on
undecodable data and on a flood, cleared only after a reset at the PLC.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

from pydantic import BaseModel

from cell.bus import (
    EVENT,
    Bus,
    BusClosedError,
    CommandContext,
    CommandError,
    DeadlineError,
    QueueOverflowError,
)
from cell.protocol import DeviceEvent, DeviceId, ErrorCode, EStop
from cell.safety.estop import EStopStatus, EStopView

__all__ = ["DUPLICATE_CHECK_S", "Agent", "AgentError", "DriverError", "EventSink", "driver_thread"]

DUPLICATE_CHECK_S = 1.0
"""How long an agent asks whether its device's liveliness token is held already."""
ESTOP_POLL_S = 0.05
"""The e-stop follower looks at the heartbeat at least this often (its period)."""


class AgentError(RuntimeError):
    """An agent that cannot start; the message says why and what to do."""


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
        except Exception:
            log.exception("%s failed", name)  # the traceback stays in this host's log
            on_event("fault", f"{name} failed (see the agent's log)")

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
        self._estop_active: bool | None = None  # told to on_estop at the first look
        self._estop_lock = threading.Lock()
        self.estop_view = EStopView(time.monotonic())
        self.failed = threading.Event()
        self.failure = ""

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Refuse a duplicate, open the driver, serve the commands, follow the e-stop, then
        declare liveliness. Raises `AgentError` if the device is on the bus already."""
        self._refuse_duplicate()
        self._open()
        self._follow()
        self.bus.declare_alive(self.device)

    def _refuse_duplicate(self) -> None:
        key = self.keys.alive(self.device)
        replies = self.bus.session.liveliness().get(key, timeout=DUPLICATE_CHECK_S)
        if any(reply.ok is not None for reply in replies):
            raise AgentError(
                f"{self.device} is already on the bus (its liveliness token {key} is held): "
                f"another agent serves it; stop that one first, or give this one another id"
            )

    def _follow(self) -> None:
        """Follow the cell's e-stop (the PLC agent, which owns it, does not); a PLC whose
        token vanishes has no heartbeat left, whatever its last message said."""
        estop = self.bus.queue(self.keys.estop(), EStop, capacity=256, on_drop=self._estop_drop)
        self.bus.watch_alive(on_vanish=self._plc_vanished, key=self.keys.alive_kind("plc"))
        self.thread(lambda: self._follow_estop(estop), "estop")

    def _plc_vanished(self, plc: DeviceId) -> None:
        self.estop_view.lost(time.monotonic(), f"{plc} vanished: its e-stop heartbeat is gone")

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
        """Run ``target`` on a supervised daemon thread: if it raises, the agent fails."""

        def run() -> None:
            try:
                target()
            except BusClosedError:
                pass
            except Exception as exc:
                if not self.stopping.is_set():
                    log.exception("%s: thread %s failed", self.device, name)
                    self.fail(f"its {name} thread failed", f"{type(exc).__name__}: {exc}")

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
        if level == "fault":
            self.fail(text)
        else:
            self.event(text, level)

    def fail(self, what: str, detail: str = "") -> None:
        """The agent cannot go on: say so on the bus (without ``detail``, which stays in this
        host's log and ``failure``) and end it, so that its liveliness token vanishes."""
        if self.failed.is_set():
            return
        self.failure = f"{what}: {detail}" if detail else what
        self.event(f"{self.device} failed: {what}; the agent exits", "fault", "agent_failed")
        self.failed.set()

    def event(self, text: str, level: str = "info", code: str = "") -> None:
        """Publish a `DeviceEvent` for the operator's log."""
        with contextlib.suppress(Exception):
            message = DeviceEvent(t_s=time.monotonic(), level=level, code=code, text=text)
            self.bus.put(self.keys.event(self.device), message, EVENT)

    @property
    def estop_active(self) -> bool:
        return self._estop_active is not False

    def estop_status(self) -> EStopStatus:
        """The e-stop as this agent sees it now."""
        return self.estop_view.status(time.monotonic())

    def refuse_during_estop(self, what: str) -> None:
        status = self.estop_status()
        self._apply_estop(status)  # a clear the follower has not told the driver yet
        if status.active:
            raise DriverError(
                ErrorCode.ESTOP,
                f"{what} refused: the cell's e-stop is active ({status.describe()}); it is "
                "reset at the PLC",
            )

    def on_estop(self, status: EStopStatus) -> None:
        """The cell's e-stop became active or clear (subclasses stop motion)."""

    def _estop_drop(self, reason: str, detail: str) -> None:
        """Whatever on the e-stop key cannot be read might have been an e-stop."""
        self.estop_view.undecodable(time.monotonic(), f"{reason}: {detail[:200]}")

    def _follow_estop(self, estop_queue: Any) -> None:
        view = self.estop_view
        while not self.stopping.is_set():
            try:
                estop: EStop = estop_queue.get(ESTOP_POLL_S)
                view.message(estop, time.monotonic())
            except DeadlineError:
                pass
            except QueueOverflowError as exc:
                view.overflow(time.monotonic(), exc.dropped)
            self._apply_estop(view.status(time.monotonic()))

    def _apply_estop(self, status: EStopStatus) -> None:
        """Tell `on_estop` when the e-stop becomes active or clear, once per change."""
        with self._estop_lock:
            if status.active == self._estop_active:
                return
            self._estop_active = status.active
            self.on_estop(status)
