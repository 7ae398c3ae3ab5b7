"""What the RSI and EGM drivers share: a robot that follows the driver's set-point every cycle.

The protocol module (`devices.robot.rsi`, `devices.robot.egm`) owns the socket: it
receives the robot's cycle message, calls `StreamingDriver.answer_cycle` for this cycle's
flange set-point, encodes and sends the answer, then calls `StreamingDriver.after_cycle`,
which reports to the agent. Everything else of `RobotDriver` lives here: motions through
`SetpointStream`, stop, e-stop, the real-time cycle handler (docs/drivers.md, the
contract with the path-compensation loop), settling, and the answer statistics that the
driver publishes as events.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from cell.kinematics import KinematicsError, SerialArm, confdata_hint
from cell.path import ToolPath
from cell.protocol import ErrorCode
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
from devices.robot.setpoints import Limits, Motion, SetpointStream, offset_between

__all__ = ["AnswerStats", "Settle", "StreamingDriver"]

log = logging.getLogger(__name__)
PLAN_ATTEMPTS = 3
"""Plans outside the lock before one under it: the stream changes under a plan only when a
motion ends or starts meanwhile."""

SWITCH_INTERVAL_S = 0.0002
"""The interpreter's thread switch interval while a streaming driver runs (see `open`)."""

HANDLER_BUDGET_FRACTION = 0.25
"""A cycle handler that takes longer than this fraction of the cycle is late: its
correction is still used, but the cycle is counted late (the contract's 'well within')."""


@dataclass(frozen=True)
class Settle:
    """When a fine point is reached: the robot within ``m`` / ``rad`` of the set-point for
    ``cycles`` cycles in a row, at most ``timeout_s`` after the set-point arrived."""

    m: float = 20e-6
    rad: float = 1e-4
    cycles: int = 10
    timeout_s: float = 3.0


@dataclass
class AnswerStats:
    """The driver's own account of its answers, published as events and read by the bench."""

    cycles: int = 0  # robot messages that decoded
    answered: int = 0
    late: int = 0  # answered later than ``late_after_s`` after the robot's message arrived
    missing: int = 0  # decoded but not answered (the driver failed in the cycle)
    garbage: int = 0  # datagrams that did not decode
    robot_skipped: int = 0  # cycles the robot's counter jumped over (its messages lost)
    handler_late: int = 0  # the real-time handler raised or overran its budget
    controller_late: int = 0  # the robot's own count of late answers (RSI Delay), if it sends one
    answer_max_s: float = 0.0
    samples: list[float] = field(default_factory=list)  # answer times, the last `KEEP` of them

    KEEP: ClassVar[int] = 100_000

    def answer(self, seconds: float, late_after_s: float) -> None:
        self.answered += 1
        if seconds > late_after_s:
            self.late += 1
        self.answer_max_s = max(self.answer_max_s, seconds)
        samples = self.samples
        samples.append(seconds)
        if len(samples) > 2 * self.KEEP:
            del samples[: self.KEEP]

    def summary(self, protocol: str) -> str:
        share = 100.0 * self.late / self.answered if self.answered else 0.0
        recent = np.asarray(self.samples[-10_000:]) * 1e3
        p99 = float(np.percentile(recent, 99)) if recent.size else 0.0
        return (
            f"{protocol}: {self.late} late answers of {self.answered} ({share:.3f} %), "
            f"{self.missing} missing, {self.garbage} undecodable, {self.robot_skipped} robot "
            f"cycles skipped, {self.controller_late} late by the robot's count; answer p99 "
            f"{p99:.2f} ms, max {self.answer_max_s * 1e3:.2f} ms"
        )


class StreamingDriver:
    """Base of the sensor-guided robot drivers (RSI, EGM): motions, corrections, reports.

    A subclass sets `protocol`, builds its socket, and runs `run_socket` on the driver
    thread that `open` starts. ``arm`` is the robot model of the cell description; the
    driver plans MoveJ and checks reach with it. All poses are T_base_flange (m).
    """

    protocol: ClassVar[str] = "stream"

    def __init__(
        self,
        device: str,
        arm: SerialArm,
        cycle_s: float,
        limits: Limits,
        settle: Settle,
        late_after_s: float,
        silence_s: float,
    ) -> None:
        self.device = device
        self.arm = arm
        self._cycle_s = cycle_s
        self.limits = limits
        self.settle = settle
        self.late_after_s = late_after_s
        self.silence_s = silence_s
        self.stats = AnswerStats()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._on_report: Callable[[RobotReport], None] = lambda report: None
        self._on_event: EventSink = lambda level, text: None
        self._handler: CycleHandler | None = None
        self._stream: SetpointStream | None = None
        self._last: RobotCycle | None = None
        self._last_arrival = 0.0
        self._estop = False
        self._tool = "tool0"
        self._fault: str | None = None
        self._settled_for = 0
        self._arrived_at: int | None = None  # cycle index where the set-point came to rest
        self._cycles = 0
        self._published_late = 0
        self._published_at = 0.0

    # -- RealtimeRobotDriver -----------------------------------------------------------------------
    @property
    def cycle_s(self) -> float:
        return self._cycle_s

    def set_cycle_handler(self, handler: CycleHandler | None) -> None:
        self._handler = handler

    # -- lifecycle ---------------------------------------------------------------------------------
    def open(
        self, on_report: Callable[[RobotReport], None], on_event: EventSink | None = None
    ) -> None:
        from devices.agent import driver_thread

        self._on_report = on_report
        if on_event is not None:
            self._on_event = on_event
        self._warm_up()
        # A thread woken by the robot's message waits for the GIL up to the switch interval
        # (5 ms by default, more than a cycle): ask the holder to let go sooner.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._bind()
        self._thread = driver_thread(
            self.run_socket, f"{self.device} {self.protocol}", self._on_event
        )

    def close(self) -> None:
        with self._lock:
            if self._stream is not None:
                self._stream.stop(ErrorCode.STOPPED, "the robot agent is shutting down")
            self._changed.notify_all()
        self._finish()
        self._stopping.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)
        self._unbind()

    # -- what a protocol implements ----------------------------------------------------------------
    def _bind(self) -> None:
        """Open the socket (``open`` calls it before the thread starts)."""
        raise NotImplementedError

    def _unbind(self) -> None:
        """Close the socket."""

    def _finish(self) -> None:
        """End the robot's guided motion cleanly before the socket closes (default: nothing)."""

    def run_socket(self) -> None:
        """The driver thread: receive, `answer_cycle`, send, `after_cycle`, until stopped."""
        raise NotImplementedError

    def _warm_up(self) -> None:
        """Run the cycle's code once before the robot connects: the first cycles' imports
        and caches would otherwise make them late (RSI stops after Timeout in a row)."""
        arm = self.arm
        q = np.clip(np.array([0.1, 0.2, 0.3, 0.4, 0.8, 0.6]), arm.q_min, arm.q_max)
        T = arm.forward_matrix(q)
        stream = SetpointStream(arm, self._cycle_s, self.limits, T)
        target = T.copy()
        target[2, 3] += 1e-3
        for kind in ("MoveL", "MoveJ"):
            try:
                stream.start(stream.plan(kind, target, 0.1, None, None, q))
                for _ in range(3):
                    stream.step()
            except (KinematicsError, ValueError):
                pass
            stream.motion = None
        self._warm_up_protocol(T, q)

    def _warm_up_protocol(self, T: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        """Decode and encode one message of the protocol (default: nothing)."""

    def _new_stream(self, stream: SetpointStream) -> None:
        """Configure a stream as the robot (re)starts its guided motion (default: nothing)."""

    def _refuse_motion(self) -> str | None:
        """Why the driver takes no motion commands at all, or None (default)."""
        return None

    # -- the cycle (protocol thread) ---------------------------------------------------------------
    def connection_lost(self, why: str) -> None:
        """The robot fell silent or restarted its guided motion: motions fail, totals reset."""
        with self._lock:
            stream = self._stream
            if stream is not None and stream.motion is not None:
                motion = stream.motion
                motion.stop_code = motion.stop_code or ErrorCode.FAULT
                motion.stop_reason = motion.stop_reason or why
                motion.arrived = True
                stream.motion = None
            self._stream = None
            self._fault = why
            self._changed.notify_all()
        last = self._last
        self._on_event("warning", f"{self.protocol}: {why}")
        if last is not None:
            self._on_report(self._report(last, moving=False, settled=False))

    def answer_cycle(self, cycle: RobotCycle, T_start: NDArray[np.float64]) -> NDArray[np.float64]:
        """This cycle's flange set-point (correction included). ``T_start`` is where the
        guided motion began, the stream's first set-point when it (re)starts."""
        handler = self._handler
        correction: Correction | None = None
        if handler is not None:
            began = time.perf_counter()
            try:
                correction = handler(cycle)
            except Exception:
                log.exception("%s: the cycle handler failed", self.device)
                self.stats.handler_late += 1
            else:
                if time.perf_counter() - began > HANDLER_BUDGET_FRACTION * self._cycle_s:
                    self.stats.handler_late += 1
        with self._lock:
            stream = self._stream
            if stream is None:
                stream = self._stream = SetpointStream(
                    self.arm, self._cycle_s, self.limits, T_start
                )
                self._new_stream(stream)
                self._fault = None
                self._arrived_at = cycle.index
            if correction is not None:
                try:
                    stream.set_correction(correction)
                except ValueError:
                    self.stats.handler_late += 1
            motion = stream.motion
            T = stream.step()
            if motion is not None and stream.motion is not motion:
                self._arrived_at = cycle.index
                self._settled_for = 0
            self._track_settling(cycle, T)
            self._last = cycle
            self._last_arrival = cycle.t_s
            self._cycles += 1
            if motion is not None or stream.motion is None:
                self._changed.notify_all()
            return T

    def _track_settling(self, cycle: RobotCycle, T_sent: NDArray[np.float64]) -> None:
        dp, rv = offset_between(T_sent, cycle.T_base_flange)
        near = float(np.linalg.norm(dp)) <= self.settle.m and (
            float(np.linalg.norm(rv)) <= self.settle.rad
        )
        self._settled_for = self._settled_for + 1 if near else 0

    def after_cycle(self, cycle: RobotCycle) -> None:
        """Report this cycle to the agent (after the answer is on the wire)."""
        stream = self._stream
        moving = stream is not None and stream.moving
        self._on_report(self._report(cycle, moving, not moving and self._is_settled()))
        now = time.monotonic()
        stats = self.stats
        if stats.late + stats.missing != self._published_late and now - self._published_at > 1.0:
            self._published_late = stats.late + stats.missing
            self._published_at = now
            self._on_event("warning", stats.summary(self.protocol))
        elif now - self._published_at > 60.0:
            self._published_at = now
            self._on_event("info", stats.summary(self.protocol))

    def _is_settled(self) -> bool:
        return self._settled_for >= self.settle.cycles

    def _report(self, cycle: RobotCycle, moving: bool, settled: bool) -> RobotReport:
        return RobotReport(
            t_s=cycle.t_s,
            T_base_flange=cycle.T_base_flange,
            joints_rad=cycle.joints_rad,
            moving=moving,
            settled=settled,
            tool=self._tool,
            soft_servo=False,
            fault=self._fault,
        )

    # -- RobotDriver -------------------------------------------------------------------------------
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
        from cell.geometry import Pose

        Pose.from_matrix(np.asarray(T_base_flange, dtype=float), "the target T_base_flange")
        target = np.asarray(T_base_flange, dtype=float)
        config, near = confdata_hint(configuration) if configuration else (None, None)

        def plan(stream: SetpointStream, q_now: NDArray[np.float64]) -> Motion:
            if stream.motion is not None and not stream.can_queue():
                raise DriverError(ErrorCode.BUSY, "a motion is under way; wait or stop it")
            return stream.plan(kind, target, speed_mps, speed_rad_s, zone_m, q_now, config, near)

        return self._launch(plan, deadline, guided=True)

    @property
    def late_cycles(self) -> int:
        """Cycles whose handler raised or overran its budget (`AnswerStats.handler_late`)."""
        return self.stats.handler_late

    def move_path(
        self,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        *,
        speed_mps: float,
        accel_mps2: float | None,
        deadline: float | None,
    ) -> MotionDone:
        """The TCP along ``path`` (base) as one motion of the set-point stream, from rest
        (`SetpointStream.plan_path`); errors as `move`."""
        tool = np.asarray(T_flange_tcp, dtype=float)

        def plan(stream: SetpointStream, q_now: NDArray[np.float64]) -> Motion:
            if stream.motion is not None:
                raise DriverError(ErrorCode.BUSY, "a motion is under way; wait or stop it")
            return stream.plan_path(path, tool, speed_mps, accel_mps2, q_now)

        return self._launch(plan, deadline, guided=False)

    def _launch(
        self,
        plan: Callable[[SetpointStream, NDArray[np.float64]], Motion],
        deadline: float | None,
        *,
        guided: bool,
    ) -> MotionDone:
        """Plan a motion and start (or queue) it. The planning (inverse kinematics along the
        path, milliseconds) runs outside the lock, so that the socket thread answers its
        cycles meanwhile (`cell bench driver`: 1.6 % of the answers late with it inside);
        the stream is then checked unchanged, else planned again, the last time under the
        lock."""
        refused = self._refuse_motion()
        if refused is not None:
            raise DriverError(ErrorCode.INVALID, f"motion refused: {refused}")
        for attempt in range(PLAN_ATTEMPTS):
            with self._lock:
                stream, q_now = self._streaming(guided)
                seen = (stream.motion, stream.T_hold)
                if attempt == PLAN_ATTEMPTS - 1:
                    return self._start(stream, self._planned(plan, stream, q_now), deadline)
            motion = self._planned(plan, stream, q_now)
            with self._lock:
                now, _ = self._streaming(guided)
                if now is stream and stream.motion is seen[0] and stream.T_hold is seen[1]:
                    return self._start(stream, motion, deadline)
        raise AssertionError("unreachable: the last attempt plans under the lock")

    def _streaming(self, guided: bool) -> tuple[SetpointStream, NDArray[np.float64]]:
        """The stream and the joints to plan from; raises when the robot cannot move."""
        if self._estop:
            raise DriverError(ErrorCode.ESTOP, "motion refused: the cell's e-stop is active")
        stream, last = self._stream, self._last
        if stream is None or last is None:
            why = self._fault or f"no {self.protocol} message from the robot yet"
            hint = "; start the robot's guided-motion program (docs/drivers.md)" if guided else ""
            raise DriverError(
                ErrorCode.INVALID, f"motion refused: the robot is not streaming ({why}){hint}"
            )
        return stream, np.asarray(last.joints_planned_rad or last.joints_rad, dtype=float)

    def _planned(
        self,
        plan: Callable[[SetpointStream, NDArray[np.float64]], Motion],
        stream: SetpointStream,
        q_now: NDArray[np.float64],
    ) -> Motion:
        with planning_refusals():
            motion = plan(stream, q_now)
            self._check_total(motion)
        return motion

    def _start(self, stream: SetpointStream, motion: Motion, deadline: float | None) -> MotionDone:
        """Under the lock: start ``motion``, or queue it behind the zone motion under way."""
        started = self._cycles
        self._settled_for = 0
        if stream.motion is not None:
            stream.queue(motion)
        else:
            stream.start(motion)
        self._changed.notify_all()
        return self._wait(motion, started, deadline)

    def _check_total(self, motion: Motion) -> None:
        """Refuse a motion the robot would refuse (RSI: its total correction range)."""

    def _wait(self, motion: Motion, started: int, deadline: float | None) -> MotionDone:
        """Wait (holding the condition) until the motion is done, stopped or failed."""
        arrived_wall: float | None = None
        while True:
            stream = self._stream
            if self._stopping.is_set():
                motion.stop_code = motion.stop_code or ErrorCode.STOPPED
                motion.stop_reason = motion.stop_reason or "the robot agent is shutting down"
            if motion.stop_code is not None and (motion.arrived or stream is None):
                raise self._stopped(motion)
            if motion.arrived or (stream is not None and stream.within_zone(motion)):
                if motion.zone_m > 0.0 or self._is_settled():
                    return self._done(started)
                arrived_wall = arrived_wall or time.monotonic()
                if time.monotonic() - arrived_wall > self.settle.timeout_s:
                    raise self._unsettled()
            if (
                deadline is not None
                and time.monotonic() >= deadline
                and motion.stop_code is None
                and stream is not None
            ):
                stream.stop(
                    ErrorCode.EXPIRED, "nobody waits for the motion any more (deadline passed)"
                )
                if motion.arrived:
                    raise self._stopped(motion)
            if self._last is not None and time.monotonic() - self._last_arrival > self.silence_s:
                motion.stop_code = motion.stop_code or ErrorCode.FAULT
                motion.stop_reason = motion.stop_reason or (
                    f"no {self.protocol} message from the robot for {self.silence_s:g} s"
                )
                raise self._stopped(motion)
            self._changed.wait(0.05)

    def _done(self, started: int) -> MotionDone:
        last = self._last
        assert last is not None
        duration = (self._cycles - started) * self._cycle_s
        return MotionDone(last.T_base_flange.copy(), last.joints_rad, duration)

    def _stopped(self, motion: Motion) -> DriverError:
        progress = f" at {100 * motion.progress:.0f} % of the way"
        code, why = motion.stop_code or ErrorCode.STOPPED, motion.stop_reason or "stopped"
        return DriverError(code, f"motion stopped{progress}: {why}")

    def _unsettled(self) -> DriverError:
        last, stream = self._last, self._stream
        off = ""
        if last is not None and stream is not None:
            dp, rv = offset_between(stream.sent, last.T_base_flange)
            off = (
                f": {np.linalg.norm(dp) * 1e3:.3f} mm / {math.degrees(np.linalg.norm(rv)):.4f}° "
                "from the set-point"
            )
        return DriverError(
            ErrorCode.FAULT,
            f"the robot did not settle within {self.settle.timeout_s:g} s of the fine point{off}",
        )

    def stop(self, code: str = ErrorCode.STOPPED, reason: str = "by a stop command") -> None:
        with self._lock:
            if self._stream is not None:
                self._stream.stop(code, reason)
            self._changed.notify_all()

    def estop(self, active: bool) -> None:
        with self._lock:
            self._estop = active
            if active and self._stream is not None:
                self._stream.stop(ErrorCode.ESTOP, "the cell's e-stop is active")
            self._changed.notify_all()

    def set_tool(
        self,
        name: str,
        T_flange_tool: NDArray[np.float64],
        mass_kg: float,
        cog_m: tuple[float, float, float],
    ) -> None:
        """The driver commands and reports the flange; the tool's name is reported back.
        The payload is the robot program's loaddata (docs/drivers.md), not set over the wire."""
        with self._lock:
            self._tool = name

    def soft_servo(
        self, active: bool, softness_percent: tuple[float, float, float, float, float, float]
    ) -> None:
        if active:
            raise DriverError(
                ErrorCode.INVALID,
                f"soft servo is not available through {self.protocol}: the servo stays stiff "
                "(use the simulated robot, or a task without soft servo)",
            )
