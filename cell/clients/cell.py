"""The controller's view of one cell: a proxy per device, one fault monitor, the sim operator.

`CellClients.connect` waits for every device of the cell description to hold its
liveliness token and publish its state, and raises `DeviceLost` naming the ones missing.
With ``lease`` (the default) it then takes the cell's lease for its ``holder``, under that
holder's own liveliness token, and a second controller is refused (`CellHeld`, naming who
holds the cell and since when). From then on one monitor thread watches the cell: a
device that vanishes (`DeviceLost`), a state stream gone stale (`DeviceStalled`), the
e-stop (`EStopActive`) and this controller's own freeze (`ControllerFault`, code
``frozen``: every state looks old because the controller was stopped, not the devices)
are reported, in order and off zenoh's threads, to the ``on_fault`` callbacks. With
``stop_robot_on_fault`` (the default) the robot is first told to stop, and when the robot
agent itself is lost or frozen, the e-stop is raised through the PLC, the second stop
path. The monitor is supervised: if it fails, that is a fault too. `check` raises the
oldest fault not yet raised.
"""

from __future__ import annotations

import itertools
import logging
import os
import queue
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable

from cell.bus import Bus, BusError, DeadlineError
from cell.celldesc import CellDescription
from cell.clients.base import DEFAULT_STALE_S, MOTION_STALE_S, DeviceClient
from cell.clients.errors import (
    CellHeld,
    ControllerFault,
    DeviceError,
    DeviceLost,
    DeviceStalled,
    EStopActive,
)
from cell.clients.freeze import awake
from cell.clients.module import Module
from cell.clients.plc import Plc
from cell.clients.robot import Robot
from cell.clients.sim import SimOperator, simulated
from cell.clients.tracker import Tracker
from cell.protocol import DeviceId

__all__ = ["MONITOR_PERIOD_S", "CellClients", "controller_id"]

log = logging.getLogger(__name__)

MONITOR_PERIOD_S = 0.02
"""How often the monitor looks at the state streams' age and the e-stop: a stall while the
robot moves (`cell.clients.base.MOTION_STALE_S`) is found within this of its limit."""
STARVED_S = 0.06
"""A gap this long between the monitor's own ticks means this process was starved (a loaded
host, a long computation holding the GIL): the streams then get `MOTION_STALE_S` to refill
before the next stall check, so that the controller's pause is not blamed on a device."""
FRESH_S = MOTION_STALE_S / 2
"""A stream younger than this is fresh: while one is, the others are held to the motion's
limit (the tracker's, at 100 Hz, is the usual witness)."""
FROZEN_FAULT_S = 1.0
"""A freeze of the controller this long is a fault: longer than its own liveliness lease,
every device looked gone or stale to it."""
RESYNC_S = 1.0
"""While a device is missing, the router is asked this often whether it holds its token."""
ESTOP_SETTLE_S = 2.0
"""How long `CellClients.connect` waits for the PLC's e-stop heartbeat to say what it is."""

_instances = itertools.count(1)


def _tell(listeners: list[Callable[[DeviceError], None]], what: DeviceError, kind: str) -> None:
    """Call each listener; one that fails is logged, and the others are still told."""
    for listener in listeners:
        try:
            listener(what)
        except Exception:
            log.exception("a %s listener failed on %s", kind, what)


def controller_id() -> DeviceId:
    """A controller id of its own for this process: ``controller/<host>-<pid>[-n]``."""
    host = re.sub(r"[^A-Za-z0-9_.\-]+", "-", socket.gethostname())[:40] or "host"
    number = next(_instances)
    suffix = "" if number == 1 else f"-{number}"
    return DeviceId("controller", f"{host}-{os.getpid()}{suffix}")


class CellClients:
    """The proxies of one cell's devices, and the faults of any of them."""

    def __init__(
        self,
        bus: Bus,
        cell: CellDescription,
        *,
        stale_after_s: float = DEFAULT_STALE_S,
        stop_robot_on_fault: bool = True,
        holder: DeviceId | None = None,
    ) -> None:
        self.bus = bus
        self.cell = cell
        self.holder = holder
        """Who this controller is on the bus: the lease's holder, or None without a lease."""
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
        self._hold_listeners: list[Callable[[DeviceError], None]] = []
        self._pending: deque[DeviceError] = deque()
        self._faults: queue.SimpleQueue[DeviceError] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._monitor: threading.Thread | None = None
        self._estop_reported = False
        self._blind_until = 0.0  # after a freeze, streams get time to refill before stalls
        self._ticked: float | None = None
        self._resynced_at = 0.0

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
        lease: bool = True,
        holder: DeviceId | None = None,
        run: str = "",
    ) -> CellClients:
        """Wait for every device's token and first state, then (``lease``) take the cell's
        lease for ``holder`` (default: `controller_id`) and ``run``.

        Raises `DeviceLost` naming the missing devices, `DeviceStalled` for one that is
        there but publishes nothing, `CellHeld` when another controller holds the cell.
        """
        if lease and holder is None:
            holder = controller_id()
        clients = cls(
            bus,
            cell,
            stale_after_s=stale_after_s,
            stop_robot_on_fault=stop_robot_on_fault,
            holder=holder if lease else None,
        )
        try:
            clients._connect(timeout_s, run)
        except BaseException:
            clients.close()
            raise
        return clients

    def _connect(self, timeout_s: float, run: str) -> None:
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
        if self.holder is not None:
            self._hold(run)
        self.plc.wait_estop_known(ESTOP_SETTLE_S)
        if simulated(self.bus):
            self.sim = SimOperator(self.bus)
        awake.started()
        self._monitor = threading.Thread(target=self._supervise, name="cell faults", daemon=True)
        self._monitor.start()

    def _hold(self, run: str) -> None:
        """Declare the holder's token (refusing a duplicate id) and take the cell's lease."""
        assert self.holder is not None
        key = self.bus.keys.alive(self.holder)
        if any(r.ok is not None for r in self.bus.session.liveliness().get(key, timeout=1.0)):
            raise CellHeld(
                str(self.holder),
                "duplicate",
                f"{self.holder} is already on the bus (its token {key} is held): another "
                "controller uses this id",
            )
        self.bus.declare_alive(self.holder)
        self.robot.take_lease(self.holder, run)

    def close(self) -> None:
        self._closed.set()
        if self._monitor is not None and self._monitor is not threading.current_thread():
            self._monitor.join(2.0)
        self.robot.release_lease()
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

    @property
    def name(self) -> str:
        return str(self.holder) if self.holder is not None else self.bus.name

    def _supervise(self) -> None:
        """The monitor thread: if the monitor itself fails, that is a fault of its own."""
        try:
            self._watch()
        except Exception as exc:
            log.exception("the cell's fault monitor failed")
            reason = f"the fault monitor failed ({type(exc).__name__}; see the log)"
            self._dispatch(ControllerFault(self.name, "monitor", reason))
        finally:
            awake.stopped()

    def _watch(self) -> None:
        """The monitor: report faults in order; look at streams and the e-stop periodically."""
        next_look = time.monotonic()
        while not self._closed.is_set():
            now = self._tick()
            try:
                fault = self._faults.get(timeout=max(next_look - now, 0.0))
            except queue.Empty:
                fault = None
            self._tick()  # a freeze is told before the faults it caused (a router that
            if fault is not None:  # dropped the frozen session: every device "lost")
                self._dispatch(fault)
                continue
            now = time.monotonic()
            next_look = now + MONITOR_PERIOD_S
            self._look(now)

    def _tick(self) -> float:
        """A freeze of this process blinds the stall checks until the streams refill; one
        longer than `FROZEN_FAULT_S` is a fault of its own (a shorter one is only logged:
        what it cost, a motion stopped on its watchdog, is blamed on it where it shows)."""
        now = time.monotonic()
        awake.tick(now)
        late = self._ticked is not None and now - self._ticked > STARVED_S
        self._ticked = now
        if late:  # this process was starved: the ages it sees now are partly its own
            self._blind_until = max(self._blind_until, now + MOTION_STALE_S)
        frozen = awake.take_freeze()
        if frozen is not None:
            self._blind_until = now + self.tracker.stale_after_s
            if frozen >= FROZEN_FAULT_S:
                self._dispatch(self._frozen(frozen))
            else:
                log.warning("this controller was starved for %.2f s", frozen)
        return now

    def _frozen(self, gap_s: float) -> ControllerFault:
        return ControllerFault(
            self.name,
            "frozen",
            f"this controller was frozen for {gap_s:.1f} s (stopped by a signal or a debugger, "
            "or starved by an overloaded machine): it could not watch the cell, so the robot "
            "stopped on its heartbeat watchdog; the devices' states looked old because of "
            "the controller's pause, not theirs",
        )

    def _look(self, now: float) -> None:
        heartbeat = self.robot._heartbeat
        if heartbeat is not None and heartbeat.failed:
            self._dispatch(
                ControllerFault(
                    self.name, "heartbeat", "the heartbeat to the robot failed (see the log)"
                )
            )
            heartbeat.failed = None
        missing = [d for d in self.devices if not d.present]
        if missing and now - self._resynced_at > RESYNC_S:
            self._resynced_at = now
            for device in missing:
                device.resync()
        if now >= self._blind_until:
            tight = self._tight_limits()
            late: DeviceError | None = None
            for device in self.devices:
                stale = device.stale_fault(device in tight)
                if stale is not None and device.fault is None and device.present:
                    if device in tight and not self._beyond_hold(device):
                        late = late or stale  # late for the motion: hold it, not yet a fault
                    else:
                        device.report(stale)
                elif stale is None and isinstance(device.fault, DeviceStalled):
                    device.clear_stall()
            self._hold_motion(late)
        # A missing heartbeat is the PLC's stall or loss, which the stream checks report
        # with their own words; here only what the key says (or garbage and floods on it).
        status = self.plc.estop_status()
        latched = status.active and status.cause in ("raised", "undecodable", "flood")
        if latched and not self._estop_reported and self.plc.present:
            self._estop_reported = True
            self._dispatch(EStopActive(self.plc.name, "estop", f"e-stop {status.describe()}"))
        elif not status.active:
            self._estop_reported = False

    def _beyond_hold(self, device: DeviceClient) -> bool:
        """Late past what a hold waits for: the stream's own limit, or for the robot, which a
        hold cannot stop if it is the one frozen, twice the motion's (then the e-stop)."""
        age = device.state_age_s() or 0.0
        limit = 2 * MOTION_STALE_S if device is self.robot else device.stale_after_s
        return age > limit

    def _hold_motion(self, late: DeviceError | None) -> None:
        """Stop the robot while a stream is late for the motion; let it go on once none is
        late and no device is at fault (a stream that stayed away is a fault by then)."""
        robot = self.robot
        if late is None:
            fresh = all(
                d.fault is None and (d.state_age_s() or 0.0) <= MOTION_STALE_S for d in self.devices
            )  # the robot stands while held, so the late stream is checked here, not by motion
            if robot.held is not None and fresh:
                log.warning("motion resumes: the streams are fresh again")
                robot.release_hold()
            return
        try:
            began = robot.hold(str(late))
        except (DeviceError, BusError) as exc:
            log.warning("could not hold the motion for %s: %s", late, exc)
            return
        if began:
            log.warning("motion held: %s", late)
            _tell(self._hold_listeners, late, "hold")

    def on_hold(self, callback: Callable[[DeviceError], None]) -> None:
        """``callback(why)`` when a stream late during motion holds it (no fault: the motion
        goes on once the stream is back; a stream that stays away becomes a fault)."""
        self._hold_listeners.append(callback)

    def _tight_limits(self) -> list[DeviceClient]:
        """The devices held to `MOTION_STALE_S` now: all of them while the robot moves, but
        only while another device's stream is fresh. When every stream is late at once, the
        cause is this controller's side (its input flooded, its host starved) or the router,
        which the liveliness tokens and the loose limit tell; a device frozen alone is late
        alone."""
        if not self.robot.in_motion:
            return []
        ages = [(device, device.state_age_s()) for device in self.devices]
        tight = []
        for device, _ in ages:
            others = [a for d, a in ages if d is not device and a is not None]
            if others and min(others) < FRESH_S:
                tight.append(device)
        return tight

    def _dispatch(self, fault: DeviceError) -> None:
        """Stop the robot and tell the listeners. A robot that cannot be told is stopped
        through the PLC at once; otherwise the listeners hear first, so that a motion the
        stop ends already finds its reason (the run's watchdog stops the robot itself,
        before it journals), and the stop here follows for a client without one."""
        self._pending.append(fault)
        robot_down = fault.device == self.robot.name and isinstance(
            fault, DeviceLost | DeviceStalled
        )
        if robot_down:
            self._stop_for(fault, robot_down)
        _tell(self._listeners, fault, "fault")
        if not robot_down:
            self._stop_for(fault, robot_down)

    def _stop_for(self, fault: DeviceError, robot_down: bool) -> None:
        try:  # whatever goes wrong here, the monitor goes on
            if self._stop_robot_on_fault and robot_down:
                self._estop_through_plc(fault)
            elif self._stop_robot_on_fault and self.robot.present:
                self.robot.stop(timeout_s=2.0)
        except (DeviceError, BusError) as exc:
            log.warning("could not stop the robot after %s: %s", fault, exc)
        except Exception:
            log.exception("stopping the robot after %s failed", fault)

    def _estop_through_plc(self, fault: DeviceError) -> None:
        """The robot agent cannot be told to stop: the second stop path is the PLC's."""
        if not self.plc.present:
            log.error("%s, and the PLC is gone too: no way left to stop the robot", fault)
            return
        try:
            self.plc.raise_estop(f"{fault}"[:1000], source=self.name)
        except (DeviceError, BusError) as exc:
            log.error("could not raise the e-stop after %s: %s", fault, exc)
