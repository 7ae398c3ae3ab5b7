"""The controller's view of one cell: a proxy per device, one fault monitor, the sim operator.

`CellClients.connect` waits for every device of the cell description to hold its
liveliness token and publish its state, and raises `DeviceLost` naming the ones missing.
From then on one monitor thread watches the cell: a device that vanishes (`DeviceLost`),
a state stream gone stale (`DeviceStalled`) and the e-stop (`EStopActive`) are reported,
in order and off zenoh's threads, to the ``on_fault`` callbacks; with
``stop_robot_on_fault`` (the default) the robot is first told to stop, so the cell fails
safe even before the controller reacts. `check` raises the oldest fault not yet raised.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable

from cell.bus import Bus, DeadlineError
from cell.celldesc import CellDescription
from cell.clients.base import DEFAULT_STALE_S, DeviceClient
from cell.clients.errors import DeviceError, DeviceLost, DeviceStalled, EStopActive
from cell.clients.module import Module
from cell.clients.plc import Plc
from cell.clients.robot import Robot
from cell.clients.sim import SimOperator, simulated
from cell.clients.tracker import Tracker
from cell.protocol import DeviceId

__all__ = ["MONITOR_PERIOD_S", "CellClients"]

log = logging.getLogger(__name__)

MONITOR_PERIOD_S = 0.1
"""How often the monitor looks at the state streams' age and the e-stop."""


class CellClients:
    """The proxies of one cell's devices, and the faults of any of them."""

    def __init__(
        self,
        bus: Bus,
        cell: CellDescription,
        *,
        stale_after_s: float = DEFAULT_STALE_S,
        stop_robot_on_fault: bool = True,
    ) -> None:
        self.bus = bus
        self.cell = cell
        options = {"stale_after_s": stale_after_s}
        self.tracker = Tracker(bus, DeviceId("tracker", cell.tracker.id), **options)
        self.robot = Robot(bus, DeviceId("robot", cell.robot.id), **options)
        self.plc = Plc(bus, DeviceId("plc", cell.plc.id), **options)
        self.modules = {
            m.id: Module(bus, DeviceId("module", m.id), **options) for m in cell.modules
        }
        self.sim: SimOperator | None = None
        self._stop_robot_on_fault = stop_robot_on_fault
        self._listeners: list[Callable[[DeviceError], None]] = []
        self._pending: deque[DeviceError] = deque()
        self._faults: queue.SimpleQueue[DeviceError] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._monitor: threading.Thread | None = None
        self._estop_reported = False

    @property
    def devices(self) -> list[DeviceClient]:
        return [self.tracker, self.robot, self.plc, *self.modules.values()]

    # -- lifecycle ----------------------------------------------------------------------------
    @classmethod
    def connect(
        cls,
        bus: Bus,
        cell: CellDescription,
        *,
        timeout_s: float = 10.0,
        stale_after_s: float = DEFAULT_STALE_S,
        stop_robot_on_fault: bool = True,
    ) -> CellClients:
        """Wait for every device's token and first state; raises `DeviceLost` naming the
        missing ones, `DeviceStalled` for one that is there but publishes nothing."""
        clients = cls(
            bus, cell, stale_after_s=stale_after_s, stop_robot_on_fault=stop_robot_on_fault
        )
        try:
            clients._connect(timeout_s)
        except BaseException:
            clients.close()
            raise
        return clients

    def _connect(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for device in self.devices:
            device.subscribe()
            device.add_listener(self._faults_of(device))
        missing = []
        presence = self.bus.presence()
        for device in self.devices:
            try:
                presence.wait_for(device.device, max(deadline - time.monotonic(), 0.0))
            except DeadlineError:
                missing.append(device.name)
        if missing:
            raise DeviceLost(
                missing[0],
                "lost",
                f"{', '.join(missing)} did not appear on the bus of cell {self.cell.id!r} "
                f"within {timeout_s:g} s: start the agents (`cell sim` for the simulated "
                "cell, `cell agent <kind>` on the plant) or check that they connect to the "
                "same router",
            )
        for device in self.devices:
            device.wait_present(max(deadline - time.monotonic(), 0.5))
        if simulated(self.bus):
            self.sim = SimOperator(self.bus)
        self._monitor = threading.Thread(target=self._watch, name="cell faults", daemon=True)
        self._monitor.start()

    def close(self) -> None:
        self._closed.set()
        if self._monitor is not None and self._monitor is not threading.current_thread():
            self._monitor.join(2.0)
        for device in self.devices:
            device.close()
        if self.sim is not None:
            self.sim.close()

    # -- faults -------------------------------------------------------------------------------
    def on_fault(self, callback: Callable[[DeviceError], None]) -> None:
        """``callback(error)`` on a vanish, a stall or the e-stop, on the monitor's thread."""
        self._listeners.append(callback)

    def check(self) -> None:
        """Raise the oldest fault not raised yet, if any."""
        if self._pending:
            raise self._pending.popleft()

    def _faults_of(self, device: DeviceClient) -> Callable[[DeviceError | None], None]:
        def changed(fault: DeviceError | None) -> None:
            if fault is not None:
                self._faults.put(fault)

        return changed

    def _watch(self) -> None:
        """The monitor: report faults in order; look at streams and the e-stop periodically."""
        next_look = time.monotonic()
        while not self._closed.is_set():
            try:
                fault = self._faults.get(timeout=max(next_look - time.monotonic(), 0.0))
            except queue.Empty:
                fault = None
            if fault is not None:
                self._dispatch(fault)
                continue
            next_look = time.monotonic() + MONITOR_PERIOD_S
            for device in self.devices:
                stale = device.stale_fault()
                if stale is not None and device.fault is None and device.present:
                    device.report(stale)
                elif stale is None and isinstance(device.fault, DeviceStalled):
                    device.clear_stall()
            estop = self.plc.estop()
            if estop is not None and estop.active and not self._estop_reported:
                self._estop_reported = True
                why = f"e-stop raised by {estop.source}"
                if estop.reason:
                    why += f": {estop.reason}"
                self._dispatch(EStopActive(self.plc.name, "estop", why))
            elif estop is not None and not estop.active:
                self._estop_reported = False

    def _dispatch(self, fault: DeviceError) -> None:
        self._pending.append(fault)
        if self._stop_robot_on_fault and fault.device != self.robot.name and self.robot.present:
            try:
                self.robot.stop(timeout_s=2.0)
            except DeviceError as exc:
                log.warning("could not stop the robot after %s: %s", fault, exc)
        for listener in self._listeners:
            try:
                listener(fault)
            except Exception:
                log.exception("a fault listener failed on %s", fault)
