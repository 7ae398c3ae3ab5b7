"""The robot agent: `RobotState` at 250 Hz while moving and 20 Hz at rest, motion commands.

A motion command (``move_l``, ``move_j``) answers once the motion has finished (a fine
point: standing still and settled; a zone: within it), or with ``reply_err`` saying why it
did not: ``unreachable``, ``joint_limit``, ``busy``, ``stopped`` (a ``stop`` command),
``estop``, ``watchdog`` (its controller's heartbeat lapsed), ``fault`` (the controller
stopped it: a collision, an unreachable correction) or ``expired`` (the querier's deadline
passed, so the robot was stopped: nobody waited for it). This is thesis 7.1.1's ordinary
program flow, MoveLSync and its "Talk" back, over the bus.

One owner (`cell.safety.lease`): a controller takes the cell's lease (``lease``) before
it moves anything, and a second one is refused, told who holds the cell and since when.
Motions, the tool and the soft servo need the current lease and a fresh heartbeat. During
a motion the holder's heartbeat (``robot/<id>/heartbeat``) is a watchdog: silent for
`cell.safety.lease.WATCHDOG_S`, or the holder's liveliness token gone, the robot stops,
whatever other controllers hold tokens. ``stop`` needs no lease: anyone may stop. Without
the PLC's e-stop heartbeat the robot refuses to move (`devices.agent.Agent`).

A driver with a real-time cycle also serves ``move_path``, ``realtime_start`` and
``realtime_stop`` (`devices.robot.realtime`, docs/realtime.md). A path is a motion like
the others; the armed loop corrects the robot at rest too, so arming it needs the lease,
and the loop is disarmed when the lease ends or changes hands, its heartbeat lapses during a
motion, its holder vanishes or the e-stop is raised.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from numpy.typing import NDArray

from cell.bus import STREAM, Bus, CommandContext, DeadlineError, QueueOverflowError
from cell.protocol import (
    Ack,
    DeviceId,
    Empty,
    ErrorCode,
    Heartbeat,
    LeaseGrant,
    LeaseRelease,
    LeaseRequest,
    MotionResult,
    MoveRequest,
    RobotState,
    SetTool,
    SoftServo,
)
from cell.safety.estop import EStopStatus
from cell.safety.lease import (
    HEARTBEAT_PERIOD_S,
    WATCHDOG_S,
    CellLease,
    Lease,
    LeaseHeld,
    LeaseRefused,
)
from devices.agent import Agent, DriverError
from devices.poses import matrix_of, pose_model
from devices.robot.driver import MotionKind, RobotDriver, RobotReport
from devices.robot.realtime import RealtimeService

__all__ = ["REST_PERIOD_S", "WATCH_PERIOD_S", "RobotAgent"]

REST_PERIOD_S = 0.05
"""State period of a robot standing still and settled (20 Hz): its state is also its
heartbeat to the controller. Every report is published while it moves."""
WATCH_PERIOD_S = 0.02
"""The motion watchdog looks at the holder's heartbeat this often."""


class RobotAgent(Agent):
    kind = "robot"

    def __init__(
        self, bus: Bus, device: DeviceId, driver: RobotDriver, *, watchdog_s: float = WATCHDOG_S
    ) -> None:
        """``watchdog_s``: how long a motion's heartbeat may be silent (a test that runs a
        robot emulator, the agent and its controller in one process, one GIL, gives more)."""
        super().__init__(bus, device)
        self.driver = driver
        self._seq = 0
        self._last_t = -1e9
        self._last: RobotReport | None = None
        self.lease = CellLease(watchdog_s=watchdog_s)
        self._motions = 0  # motion commands running now
        self._motions_lock = threading.Lock()
        self._halted = False  # the watchdog stopped the motion under way
        self._realtime: RealtimeService | None = None  # served once the agent opens

    def _open(self) -> None:
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self.serve("move_l", lambda request, context: self._move("MoveL", request, context))
        self.serve("move_j", lambda request, context: self._move("MoveJ", request, context))
        self.serve("stop", self._stop)
        self.serve("set_tool", self._set_tool)
        self.serve("soft_servo", self._soft_servo)
        self.serve("lease", self._take_lease)
        self.serve("release", self._release)
        self._heartbeats = self.bus.queue(self.keys.heartbeat(self.device), Heartbeat, capacity=256)
        self._realtime = RealtimeService(self, self.driver, self._reported_joints)
        self._controllers = self.bus.watch_alive(
            on_vanish=self._controller_vanished, key=self.keys.alive_kind("controller")
        )
        self.driver.open(self._on_report, self.driver_event)
        self.thread(self._watch_motion, "watchdog")

    def _close(self) -> None:
        if self._realtime is not None:
            self._realtime.close()
        self.driver.close()

    def _reported_joints(self) -> NDArray[np.float64] | None:
        last = self._last
        return None if last is None else np.array(last.joints_rad)

    # -- state ------------------------------------------------------------------------------
    def _on_report(self, report: RobotReport) -> None:
        last = self._last
        now = time.monotonic()
        busy = report.moving or not report.settled
        changed = last is None or (
            (last.moving, last.settled, last.tool, last.soft_servo, last.fault)
            != (report.moving, report.settled, report.tool, report.soft_servo, report.fault)
        )
        if not (busy or changed or now - self._last_t >= REST_PERIOD_S):
            return
        self._last, self._last_t = report, now
        self._publisher.put(
            RobotState(
                seq=self._seq,
                t_s=report.t_s,
                T_base_flange=pose_model(report.T_base_flange),
                joints_rad=report.joints_rad,
                moving=report.moving,
                settled=report.settled,
                tool=report.tool,
                soft_servo=report.soft_servo,
                fault=report.fault,
            )
        )
        self._seq += 1

    # -- the lease and its watchdog ---------------------------------------------------------
    def _take_lease(self, request: LeaseRequest, context: CommandContext) -> LeaseGrant:
        try:
            lease = self.lease.acquire(
                request.holder,
                host=request.host,
                pid=request.pid,
                run=request.run,
                now=time.monotonic(),
                wall=time.time(),
            )
        except LeaseHeld as exc:
            raise DriverError(ErrorCode.HELD, str(exc)) from None
        self.event(f"the cell's lease is held by {lease.describe()}", "info", "lease")
        return LeaseGrant(
            lease=lease.id,
            holder=lease.holder,
            host=lease.host,
            pid=lease.pid,
            run=lease.run,
            since=lease.since,
            ttl_s=self.lease.ttl_s,
            heartbeat_s=HEARTBEAT_PERIOD_S,
            watchdog_s=self.lease.watchdog_s,
        )

    def _release(self, request: LeaseRelease, context: CommandContext) -> Ack:
        if not self.lease.release(request.lease):
            raise DriverError(ErrorCode.LEASE, "release refused: that is not the cell's lease")
        return Ack(detail="lease released")

    def _authorise(self, lease_id: str, what: str) -> Lease:
        try:
            return self.lease.authorise(lease_id, time.monotonic(), what)
        except LeaseRefused as exc:
            raise DriverError(ErrorCode.LEASE, str(exc)) from None

    def authorise(self, lease_id: str, what: str) -> Lease:
        """The current lease if ``lease_id`` is it with a fresh heartbeat; else `DriverError`
        (code ``lease``) saying why."""
        return self._authorise(lease_id, what)

    @contextmanager
    def motion(self) -> Iterator[None]:
        """A motion command runs: the watchdog watches its heartbeat meanwhile."""
        with self._motions_lock:
            self._motions += 1
            self._halted = False
        try:
            yield
        finally:
            with self._motions_lock:
                self._motions -= 1

    def _watch_motion(self) -> None:
        """Renew the lease from heartbeats; stop a motion whose heartbeat has lapsed."""
        while not self.stopping.is_set():
            try:
                heartbeat = self._heartbeats.get(WATCH_PERIOD_S)
                self.lease.heartbeat(heartbeat.lease, time.monotonic())
            except DeadlineError:
                pass
            except QueueOverflowError:
                pass  # counted by the queue; a flood of heartbeats renews nothing forged
            self._watch_realtime()
            moving = self._motions > 0 or (self._last is not None and self._last.moving)
            if not moving:
                self._halted = False
                continue
            if self._halted:
                continue
            lease, silent = self.lease.silence_s(time.monotonic())
            if lease is not None and silent > self.lease.watchdog_s:
                lease, silent = self._heard_late()
            if lease is None:
                self._halt("the cell's lease ended (its heartbeat lapsed or was released)")
            elif silent > self.lease.watchdog_s:
                self._halt(
                    f"no heartbeat from {lease.holder} for {silent:.3f} s (watchdog "
                    f"{self.lease.watchdog_s:g} s)"
                )

    def _watch_realtime(self) -> None:
        """Disarm the real-time loop once the lease that armed it has ended (at rest its
        heartbeat may pause up to the lease's ttl, as for any holder) or, during a motion,
        gone silent for the watchdog's time (the motion stops too)."""
        realtime = self._realtime
        armed = None if realtime is None else realtime.armed_by
        if realtime is None or armed is None:
            return
        lease, silent = self.lease.silence_s(time.monotonic())
        moving = self._motions > 0 or (self._last is not None and self._last.moving)
        if not moving:
            silent = 0.0
        elif lease is not None and lease.id == armed and silent > self.lease.watchdog_s:
            lease, silent = self._heard_late()
        if lease is None or lease.id != armed:
            realtime.disarm("the cell's lease that armed it ended")
        elif silent > self.lease.watchdog_s:
            realtime.disarm(
                f"no heartbeat from {lease.holder} for {silent:.3f} s (watchdog "
                f"{self.lease.watchdog_s:g} s)"
            )

    def _heard_late(self) -> tuple[Lease | None, float]:
        """Before a stop, let a heartbeat that this busy process has not taken in yet arrive
        (zenoh hands it over on a thread that waits for the same interpreter)."""
        for _ in range(2):
            try:
                heartbeat = self._heartbeats.get(0.005)
            except (DeadlineError, QueueOverflowError):
                continue
            self.lease.heartbeat(heartbeat.lease, time.monotonic())
        return self.lease.silence_s(time.monotonic())

    def _halt(self, why: str) -> None:
        self._halted = True
        self.driver.stop(ErrorCode.WATCHDOG, f"{why}: motion stopped")
        self.event(f"motion stopped: {why}", "warning", "watchdog")

    def _controller_vanished(self, controller: DeviceId) -> None:
        lease = self.lease.holder_gone(str(controller))
        if lease is None:
            return
        self._halted = True
        self.driver.stop(ErrorCode.WATCHDOG, f"its controller {controller} vanished")
        self._disarm(f"its controller {controller} vanished")
        self.event(f"{controller}, the holder of the cell's lease, vanished: motion stopped")

    # -- commands ---------------------------------------------------------------------------
    def _move(
        self, kind: MotionKind, request: MoveRequest, context: CommandContext
    ) -> MotionResult:
        self.refuse_during_estop(kind)
        self._authorise(request.lease, kind)
        with self.motion():
            done = self.driver.move(
                kind,
                matrix_of(request.T_base_flange),
                speed_mps=request.speed_mps,
                speed_rad_s=request.speed_rad_s,
                zone_m=request.zone_m,
                configuration=request.configuration,
                deadline=context.deadline,
            )
        return MotionResult(
            T_base_flange=pose_model(done.T_base_flange),
            joints_rad=done.joints_rad,
            duration_s=max(done.duration_s, 0.0),
        )

    def _stop(self, request: Empty, context: CommandContext) -> Ack:
        self.driver.stop()
        return Ack(detail="stopped")

    def _set_tool(self, request: SetTool, context: CommandContext) -> Ack:
        self._authorise(request.lease, "set_tool")
        self.driver.set_tool(
            request.name, matrix_of(request.T_flange_tool), request.mass_kg, request.cog_m
        )
        return Ack(detail=f"tool {request.name}")

    def _soft_servo(self, request: SoftServo, context: CommandContext) -> Ack:
        if request.active:
            self.refuse_during_estop("soft_servo")
            self._authorise(request.lease, "soft_servo")
        self.driver.soft_servo(request.active, request.softness_percent)
        return Ack(detail="soft servo on" if request.active else "soft servo off")

    def on_estop(self, status: EStopStatus) -> None:
        self.driver.estop(status.active)
        if status.active:
            self._disarm("the cell's e-stop is active")
        state = "active" if status.active else "clear"
        self.event(f"e-stop {state}: {status.describe()}", "warning", "estop")

    def _disarm(self, why: str) -> None:
        if self._realtime is not None:
            self._realtime.disarm(why)
