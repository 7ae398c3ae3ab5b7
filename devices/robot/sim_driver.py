"""The simulated IRB4400 and what it carries, stepped in real time at its 4 ms tick.

The robot agent owns these bodies of the simulated cell (docs/simulation.md): the flange,
c1, c2, the chuck and what it clamps (``chuck.capto``), the drill and its ``bushing``, and
the static ``base`` and drill frame (``<frame>.capto``, ``<frame>``). It runs the drill's
process model, reading spindle and feed from the PLC agent's applied outputs and publishing
the sensors (chuck clamped, pre-pressure, depth reached) that the PLC agent copies into its
inputs, and the holes drilled. A docked module's contact law, from that module's agent, is
solved with the robot's compliance in every tick (`devices.sim.end_effector.ContactCoupling`).

The controller's interface is modelled as WebWare (thesis 5.1.3, tables 5.2-5.4): a command
reaches the controller after a variable write (mean 4.8 ms), a motion's end is signalled
back after a variable read (9.1 ms), and every reported position is as old as a
current-position read (mean 24.7 ms, 7.8-50.8 ms).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from cell.bus import Bus, CommandContext
from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.kinematics import SerialArm, confdata_hint
from cell.path import ToolPath
from cell.protocol import (
    Ack,
    DeviceId,
    DrilledHole,
    ErrorCode,
    MountTool,
    SimModuleTruth,
    SimPlcTruth,
    SimTrackerTruth,
)
from devices.agent import DriverError, EventSink
from devices.robot.driver import (
    Correction,
    CycleHandler,
    MotionDone,
    MotionKind,
    RobotCycle,
    RobotReport,
    planning_refusals,
)
from devices.sim.end_effector import ROBOT_TICK_S, EndEffector
from devices.sim.modules import ContactLaw, contact_law
from devices.sim.robot import MotionStatus, RobotBusyError, SimRobot
from devices.sim.seeding import rng_for
from devices.sim.truth import SimWorldError, resolve_truth, with_seed
from devices.sim.world import READY_T_BASE_FLANGE, robot_at
from devices.simdriver import SimDriver
from devices.simlink import BodyPublisher

__all__ = ["MAX_TCP_SPEED_MPS", "SimRobotDriver"]

MAX_TCP_SPEED_MPS = 2.2
"""IRB4400 top TCP speed, m/s (an assumption from ABB's data): a MoveJ's speed_mps maps to
the fraction of the axes' top speed (RAPID speeddata for MoveJ scales the axes)."""

MAX_BEHIND_S = 0.1  # when the tick thread falls further behind, simulated time slips
CYCLE_DEADLINE_S = 0.002
"""A cycle handler's correction must be back this long after the cycle's instant, or it is
late: the robot holds the last correction (EGM and RSI expect the answer within the cycle)."""
MAX_LATE_CYCLES = 25
"""Consecutive late or missing corrections after which the motion stops (100 ms, as RSI
stops a path whose sensor stopped answering)."""
MODULE_WRENCH_MAX_AGE_S = 2.0  # a docked module's wrench older than this no longer loads


@dataclass
class _Pending:
    """A motion the agent waits on, and why it was stopped if it was."""

    started_s: float
    stop_code: str | None = None
    stop_reason: str | None = None


class SimRobotDriver(SimDriver[Callable[[RobotReport], None]]):
    """The `RobotDriver` of the simulated robot cell: real-time ticks, sim truth on the bus."""

    worker = "ticks"

    def __init__(self, bus: Bus, device: DeviceId, cell: CellDescription) -> None:
        super().__init__(bus, device, cell, threading.RLock())
        self._changed = threading.Condition(self._lock)
        self._estop = False
        self._enabled = True
        self._tool = "tool0"
        self.cycle_s = ROBOT_TICK_S
        self.cycle_deadline_s = CYCLE_DEADLINE_S
        self.late_cycles = 0
        self.late_ticks = 0
        self.clamped_cycles = 0
        self._handler: CycleHandler | None = None
        self._cycle_index = 0
        self._last_cycle_t = 0.0
        self._late_run = 0
        link = self.link
        self._modules = [m.id for m in cell.modules]
        self._plc_truth = link.watch_truth(DeviceId("plc", cell.plc.id), SimPlcTruth)
        self._tracker_truth = link.watch_truth(
            DeviceId("tracker", cell.tracker.id), SimTrackerTruth
        )
        self._module_truth = {
            m: link.watch_truth(DeviceId("module", m), SimModuleTruth) for m in self._modules
        }
        for module in self._modules:
            link.watch_body(f"{module}.capto")
        self._truth = link.truth()
        self._bodies: dict[str, BodyPublisher] = {}
        link.serve("mount_tool", self._mount_tool)
        self._serve()

    def open(
        self, on_report: Callable[[RobotReport], None], on_event: EventSink | None = None
    ) -> None:
        """The protocol's ``open``, its parameters by their names (`SimDriver.open`)."""
        super().open(on_report, on_event)

    # -- the model ----------------------------------------------------------------------------
    def _build(self, seed: int) -> None:
        """A robot and end effector of the cell drawn with ``seed``, at the start pose."""
        cell = with_seed(self.cell, seed)
        truth = resolve_truth(cell)
        self.robot: SimRobot = robot_at(cell, READY_T_BASE_FLANGE)
        self.end_effector = EndEffector(
            cell, truth, self.robot, rng_for(seed, "robot", "repeatability"), self._sim_event
        )
        if cell.sim.tool is not None:
            self.end_effector.mount_tool(0.0, cell.sim.tool)
        self._static = {"base": truth.T_world_base.matrix}
        frame = self.end_effector.frame
        if frame is not None:
            self._static[f"{frame.id}.capto"] = frame.T_world_capto.matrix
            self._static[frame.id] = frame.T_world_frame.matrix
        self._pending: _Pending | None = None
        self._stop_text: str | None = None
        self._in_flight: deque[tuple[float, RobotReport]] = deque()  # (due, report)
        self._delay_s = 0.0
        self._soft = False

    def reset(self, seed: int) -> None:
        """A new cell from ``seed``: the robot back at the start pose, nothing in flight."""
        with self._lock:
            pending = self._pending
            if pending is not None:
                pending.stop_code = ErrorCode.STOPPED
                pending.stop_reason = "the simulated cell was reset"
            super().reset(seed)
            self._changed.notify_all()

    def _sim_event(self, t: float, source: str, message: str) -> None:
        if source in ("robot", "drill") and "stop" in message:
            self._stop_text = message
        self._on_event("warning" if "stop" in message else "info", f"{source}: {message}")

    def _wake(self) -> None:
        with self._lock:
            self._changed.notify_all()

    def _run(self) -> None:
        """The 4 ms tick in wall-clock time; behind by more than 0.1 s, simulated time slips."""
        next_t = time.monotonic()
        while not self._stopping.is_set():
            next_t += ROBOT_TICK_S
            delay = next_t - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            behind = time.monotonic() - next_t
            ticks = 1
            if behind > MAX_BEHIND_S:
                next_t = time.monotonic()
            elif behind > ROBOT_TICK_S:
                ticks += int(behind / ROBOT_TICK_S)
                next_t += (ticks - 1) * ROBOT_TICK_S
            with self._lock:
                for k in range(ticks):
                    self._tick()
                    self._cycle(next_t - (ticks - 1 - k) * ROBOT_TICK_S)
                reports = self._reports()
                self._publish_truth()
                self._changed.notify_all()
            for report in reports:
                self._on_update(report)

    def _tick(self) -> None:
        link, end_effector, robot = self.link, self.end_effector, self.robot
        t = robot.time_s + ROBOT_TICK_S
        plc = link.current(self._plc_truth)
        applied = plc.applied if plc is not None else {}
        self._follow_enable(plc is None or plc.robot_enabled)
        reflector_on_module = self._follow_reflector()
        change = end_effector.actuate_chuck(
            t, applied.get("chuck_release", False), self._captos, reflector_on_module
        )
        if change is not None and change.released == "reflector":
            self._on_event("warning", "chuck: the reflector fell out of the opened chuck")
        robot.step(ROBOT_TICK_S)
        end_effector.update_flange()
        end_effector.apply_loads(
            t,
            self._module_load(),
            applied.get("spindle_on", False),
            applied.get("drill_feed", False),
        )

    # -- the real-time correction cycle (docs/realtime.md) ------------------------------------
    @property
    def arm(self) -> SerialArm:
        """The nominal kinematics the controller believes (for the loop's feed-forward)."""
        return self.robot.nominal

    def set_cycle_handler(self, handler: CycleHandler | None) -> None:
        """The handler called every 4 ms tick; None ends the sensor interface (the
        correction is kept until the robot stands still, then folded into its set-point)."""
        with self._lock:
            self._handler = handler
            self._late_run = 0
            if handler is None:
                self.robot.set_override(1.0)

    def _cycle(self, due_s: float) -> None:
        """Report this tick to the handler and apply its correction for the next tick.

        ``due_s`` is the tick's nominal instant. The cycle's ``t_s`` is when the tick was
        computed, which is when its state became what the tracker can see (the tracker
        samples the truth the ticks publish), and the answer counts as late when it comes
        back more than the deadline after that. A tick thread that wakes late is the
        simulated controller's own lateness, counted apart (``late_ticks``).
        """
        robot = self.robot
        self._cycle_index += 1
        handler = self._handler
        if handler is None:
            if not robot.moving:
                robot.fold_realtime_correction()
            return
        t_s = max(time.monotonic(), self._last_cycle_t + 1e-6)
        self._last_cycle_t = t_s
        if t_s - due_s > self.cycle_deadline_s:
            self.late_ticks += 1
        cycle = RobotCycle(
            index=self._cycle_index,
            t_s=t_s,
            T_base_flange=robot.reported_flange_pose().matrix,
            T_base_flange_planned=robot.planned_flange_matrix(),
            joints_rad=tuple(float(q) for q in robot.joints_rad),  # type: ignore[arg-type]
            joints_planned_rad=tuple(float(q) for q in robot.setpoint_rad),  # type: ignore[arg-type]
            moving=robot.moving,
        )
        try:
            correction = handler(cycle)
        except Exception as exc:  # a failing handler is a late one: hold, count, go on
            correction = None
            self._on_event("warning", f"real-time handler failed: {type(exc).__name__}: {exc}")
        late = time.monotonic() - t_s > self.cycle_deadline_s
        if correction is None or late:
            self.late_cycles += 1
            self._late_run += 1
            if self._late_run == MAX_LATE_CYCLES and robot.moving:
                self._halt(
                    ErrorCode.FAULT,
                    f"the real-time correction missed {MAX_LATE_CYCLES} cycles in a row",
                )
            return
        self._late_run = 0
        self._apply(correction)

    def _apply(self, correction: Correction) -> None:
        if self._estop or not self._enabled:
            return  # braked: the set-point holds whatever the loop asks
        robot = self.robot
        pending = self._pending
        if correction.stop and robot.moving and pending is not None and pending.stop_code is None:
            self._halt(
                ErrorCode.FAULT, "the real-time loop stopped the path: its measurements went stale"
            )
        try:
            robot.set_override(min(max(correction.override, 1e-3), 1.0))
            robot.set_realtime_correction(correction.translation_m, correction.rotation_rad)
        except ValueError as exc:
            self.clamped_cycles += 1  # a step beyond the controller's limit: refused, held
            if self.clamped_cycles == 1:
                self._on_event("warning", f"real-time correction refused: {exc}")

    def _follow_enable(self, enabled: bool) -> None:
        """The PLC bridge's enable bit, wired to the controller: dropping it stops the robot."""
        if self._enabled and not enabled:
            self._halt(ErrorCode.ESTOP, "the PLC dropped the robot's enable (e-stop, abort or bus)")
            self._on_event("warning", "robot: stopped, the PLC dropped its enable")
        self._enabled = enabled

    def _captos(self) -> dict[str, NDArray[np.float64]]:
        captos = {}
        for module in self._modules:
            T = self.link.body_matrix(f"{module}.capto")
            if T is not None:
                captos[module] = T
        return captos

    def _follow_reflector(self) -> str | None:
        """Hold a reflector the operator put in the chuck; the module a reflector sits on."""
        tracker = self.link.current(self._tracker_truth)
        places = set(tracker.reflectors.values()) if tracker is not None else set()
        chuck = self.end_effector.chuck
        if "chuck" in places and chuck.holds is None and chuck.closed:
            self.end_effector.hold_reflector(True)
        elif "chuck" not in places and chuck.holds == "reflector":
            self.end_effector.hold_reflector(False)
        return next((place for place in places if place in self._modules), None)

    def _module_load(self) -> ContactLaw | None:
        """The held module's contact law from its agent's truth, solved here each tick."""
        module = self.end_effector.holds_module
        if module is None:
            return None
        truth = self.link.current(self._module_truth[module], MODULE_WRENCH_MAX_AGE_S)
        if truth is None or not truth.docked or truth.contact is None:
            return None
        return contact_law(module, truth.contact, truth.locked)

    # -- reports and truth ------------------------------------------------------------------
    def _reports(self) -> list[RobotReport]:
        """This tick's report joins the line; the controller gets those whose delay is up.

        Each report is delayed by a current-position read (thesis table 5.4), but never
        overtakes the one before: d_k = max(drawn, d_(k-1) − 4 ms), so every report arrives,
        in order, at the controller's rate.
        """
        robot = self.robot
        now = time.monotonic()
        delay = max(robot.latency.read_position_s(), self._delay_s - ROBOT_TICK_S)
        self._delay_s = delay
        report = RobotReport(
            t_s=now,
            T_base_flange=robot.reported_flange_pose().matrix,
            joints_rad=tuple(float(q) for q in robot.joints_rad),  # type: ignore[arg-type]
            moving=robot.moving,
            settled=robot.settled,
            tool=self._tool,
            soft_servo=self._soft,
            fault=robot.fault or self._stop_text,
        )
        self._in_flight.append((now + delay, report))
        due = []
        while self._in_flight and self._in_flight[0][0] <= now:
            due.append(self._in_flight.popleft()[1])
        return due

    def _publish_truth(self, force: bool = False) -> None:
        end_effector = self.end_effector
        for name, T in end_effector.bodies().items():
            self._body(name).publish(T, force)
        for name, T in self._static.items():
            self._body(name).publish(T, force)
        chuck = end_effector.chuck
        self._truth.publish(
            force,
            chuck_closed=chuck.closed,
            chuck_holds=chuck.holds,
            tool=end_effector.tool,
            sensors=end_effector.sensors(),
            holes=tuple(DrilledHole(**asdict(h)) for h in end_effector.drilled_holes),
        )

    def _body(self, name: str) -> BodyPublisher:
        publisher = self._bodies.get(name)
        if publisher is None:
            publisher = self._bodies[name] = self.link.body(name)
        return publisher

    # -- commands -------------------------------------------------------------------------------
    def _wait(self, seconds: float) -> None:
        """The controller interface's latency (WebWare, thesis tables 5.2-5.3)."""
        self._stopping.wait(seconds)

    def move(
        self,
        kind: MotionKind,
        T_base_flange: NDArray[np.float64],
        *,
        speed_mps: float,
        speed_rad_s: float | None,
        zone_m: float | None,
        configuration: tuple[int, int, int, int] | None,
        deadline: float | None,
    ) -> MotionDone:
        self._wait(self.robot.latency.write_variable_s())
        target = Pose.from_matrix(T_base_flange, "the target T_base_flange")
        with self._lock:
            if self._estop or not self._enabled:
                why = "the cell's e-stop is active" if self._estop else "the PLC holds no enable"
                raise DriverError(ErrorCode.ESTOP, f"motion refused: {why}")
            robot = self.robot
            try:
                with planning_refusals():
                    if kind == "MoveL":
                        rot = {} if speed_rad_s is None else {"rot_speed_rad_s": speed_rad_s}
                        robot.move_l(target, speed_mps, zone_m or 0.0, **rot)
                    else:
                        config = confdata_hint(configuration)[0] if configuration else None
                        fraction = min(max(speed_mps / MAX_TCP_SPEED_MPS, 1e-3), 1.0)
                        robot.move_j(target, fraction, zone_m or 0.0, config)
            except RobotBusyError as exc:
                raise DriverError(ErrorCode.BUSY, str(exc)) from None
            status = robot.motion
            assert status is not None
            pending = self._pending = _Pending(status.started_s)
            self._stop_text = None
            status = self._wait_motion(pending, deadline)
            self._pending = None
            if pending.stop_code is None and status is not None and status.phase == "done":
                report = self.robot.reported_flange_pose().matrix
                joints = tuple(float(q) for q in self.robot.joints_rad)
                duration = (status.finished_s or self.robot.time_s) - status.started_s
            else:
                raise self._stopped(pending, status)
        self._wait(self.robot.latency.read_variable_s())  # "Talk": the end signalled back
        return MotionDone(report, joints, duration)  # type: ignore[arg-type]

    def move_path(
        self,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        *,
        speed_mps: float,
        accel_mps2: float | None,
        deadline: float | None,
    ) -> MotionDone:
        self._wait(self.robot.latency.write_variable_s())
        with self._lock:
            if self._estop or not self._enabled:
                why = "the cell's e-stop is active" if self._estop else "the PLC holds no enable"
                raise DriverError(ErrorCode.ESTOP, f"path refused: {why}")
            robot = self.robot
            accel = {} if accel_mps2 is None else {"accel_mps2": accel_mps2}
            try:
                with planning_refusals():
                    robot.move_path(path, speed_mps, T_flange_tcp, **accel)
            except RobotBusyError as exc:
                raise DriverError(ErrorCode.BUSY, str(exc)) from None
            status = robot.motion
            assert status is not None
            pending = self._pending = _Pending(status.started_s)
            self._stop_text = None
            status = self._wait_motion(pending, deadline)
            self._pending = None
            if pending.stop_code is None and status is not None and status.phase == "done":
                report = robot.reported_flange_pose().matrix
                joints = tuple(float(q) for q in robot.joints_rad)
                duration = (status.finished_s or robot.time_s) - status.started_s
            else:
                raise self._stopped(pending, status)
        self._wait(self.robot.latency.read_variable_s())
        return MotionDone(report, joints, duration)  # type: ignore[arg-type]

    def _wait_motion(self, pending: _Pending, deadline: float | None) -> MotionStatus | None:
        """Wait (holding the condition) until the motion is done or stopped."""
        while True:
            status = self.robot.motion
            if self._stopping.is_set() or status is None or status.started_s != pending.started_s:
                pending.stop_code = pending.stop_code or ErrorCode.STOPPED
                pending.stop_reason = pending.stop_reason or "the robot agent is shutting down"
                return status
            if status.phase in ("done", "stopped"):
                return status
            if deadline is not None and time.monotonic() >= deadline and not pending.stop_code:
                pending.stop_code = ErrorCode.EXPIRED
                pending.stop_reason = "nobody waits for the motion any more (deadline passed)"
                self.robot.stop()
            self._changed.wait(0.05)

    def _stopped(self, pending: _Pending, status: MotionStatus | None) -> DriverError:
        progress = f" at {100 * status.progress:.0f} % of the way" if status is not None else ""
        if pending.stop_code is not None:
            code, why = pending.stop_code, pending.stop_reason or "stopped"
        elif self.robot.fault or self._stop_text:
            code, why = ErrorCode.FAULT, self.robot.fault or self._stop_text or ""
        else:
            code, why = ErrorCode.STOPPED, "stopped"
        return DriverError(code, f"motion stopped{progress}: {why}")

    def stop(self, code: str = ErrorCode.STOPPED, reason: str = "by a stop command") -> None:
        self._wait(self.robot.latency.write_variable_s())
        with self._lock:
            self._halt(code, reason)

    def _halt(self, code: str, reason: str) -> None:
        pending = self._pending
        if pending is not None and pending.stop_code is None:
            pending.stop_code, pending.stop_reason = code, reason
        if self.robot.moving:
            self.robot.stop()
        self._changed.notify_all()

    def estop(self, active: bool) -> None:
        with self._lock:
            self._estop = active
            if active:
                self._halt(ErrorCode.ESTOP, "the cell's e-stop is active")

    def set_tool(
        self,
        name: str,
        T_flange_tool: NDArray[np.float64],
        mass_kg: float,
        cog_m: tuple[float, float, float],
    ) -> None:
        """The controller's active tooldata. The arm deflects under the true payload (what
        the chuck holds), whatever loaddata says: a wrong loaddata would cost path accuracy
        on a real S4, which this model does not show."""
        self._wait(self.robot.latency.write_variable_s())
        with self._lock:
            self._tool = name

    def soft_servo(
        self, active: bool, softness_percent: tuple[float, float, float, float, float, float]
    ) -> None:
        self._wait(self.robot.latency.write_variable_s())
        with self._lock:
            if active:
                self.robot.soft_servo({i + 1: s for i, s in enumerate(softness_percent)})
            else:
                self.robot.soft_servo_off()
            self._soft = active
            ramp_s = self.robot.params.soft_servo_ramp_s
        self._wait(ramp_s)  # thesis app. A: "takes 0.5 s to activate fully"

    # -- sim commands -------------------------------------------------------------------------
    def _mount_tool(self, request: MountTool, context: CommandContext) -> Ack:
        with self._lock:
            try:
                self.end_effector.mount_tool(self.robot.time_s, request.tool)
            except SimWorldError as exc:
                raise DriverError(ErrorCode.INVALID, str(exc)) from None
            self._publish_truth(force=True)
        return Ack(detail=f"{request.tool or 'no tool'} in the chuck of {self.device}")
