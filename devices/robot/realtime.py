"""The real-time loop in the robot agent's process: tracker samples in, corrections out.

`RealtimeRunner` is what the robot agent arms on ``realtime_start``. It reads the tracker's
stream of the loop's target on a thread of its own (decoding and the frame change happen
there, never in the cycle), and installs a cycle handler on the driver, which calls it
every 4 ms from the driver's own thread (docs/realtime.md, the driver's side). Each cycle
hands the new measurements to the pure law (`cell.realtime.PathCompensation`), adds the
path's feed-forward (`cell.reversal`) and returns the cumulative correction. Nothing in a
cycle touches the bus or blocks: the loop's state goes out from a publisher thread at 50 Hz
(`RealtimeState` on ``robot/<id>/realtime``), for the controller and the dashboard.

Measured per cycle, for the summary and `cell bench realtime`: the period between cycles,
the handler's own compute time, the cycles whose answer missed the driver's deadline, and
the latency from a tracker sample's instant to the correction that used it.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cell.bus import STREAM, Bus, CommandContext, DeadlineError, QueueOverflowError
from cell.kinematics import SerialArm
from cell.path import ToolPath
from cell.pose_model import MAX_POSITION_M
from cell.protocol import (
    Ack,
    DeviceId,
    Empty,
    ErrorCode,
    MotionResult,
    MovePath,
    RealtimeStart,
    RealtimeState,
    RealtimeSummary,
    TrackerSample,
)
from cell.realtime import Cycle, CycleOutput, LoopState, Measurement, PathCompensation
from cell.reversal import (
    FeedForward,
    ReversalModel,
    combine,
    flange_jacobians,
    identify,
    point_jacobians,
)
from devices.agent import DriverError
from devices.poses import matrix_of, pose_model
from devices.robot.driver import Correction, RobotCycle

if TYPE_CHECKING:
    from devices.robot.agent import RobotAgent

__all__ = ["PathPlan", "RealtimeRunner", "RealtimeService", "percentiles"]

PUBLISH_PERIOD_S = 0.02  # the loop's state stream, 50 Hz
RECORD_LIMIT = 1_000_000  # cycles kept for the summary's statistics (over an hour at 250 Hz)
PATH_SAMPLE_M = 0.002


def percentiles(values: list[float] | NDArray[np.float64]) -> dict[str, float]:
    """p50, p99, p99.9 and max of a sample (empty: an empty dict)."""
    if len(values) == 0:
        return {}
    a = np.asarray(values, dtype=float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "p99.9": float(np.percentile(a, 99.9)),
        "max": float(a.max()),
    }


@dataclass
class PathPlan:
    """The path under way, sampled for the feed-forward and for locating each cycle on it."""

    tcp_m: NDArray[np.float64]  # (n, 3) planned TCP positions in base
    s_m: NDArray[np.float64]
    joints: NDArray[np.float64]
    jacobians: NDArray[np.float64]  # (n, 3, 6) of the loop's target, for the identification
    T_flange_tcp: NDArray[np.float64]
    feed_forward: FeedForward | None = None
    index: int = 0

    @classmethod
    def sample(
        cls,
        arm: SerialArm,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        q_start: NDArray[np.float64],
        model: ReversalModel | None,
        p_flange_target: NDArray[np.float64] | None = None,
    ) -> PathPlan:
        """The path through the nominal inverse kinematics, every 2 mm, from ``q_start``;
        ``p_flange_target`` is the loop's target on the flange (the TCP if None)."""
        n = max(2, math.ceil(path.length_m / PATH_SAMPLE_M))
        s = np.linspace(0.0, path.length_m, n + 1)
        T_tcp_flange = np.linalg.inv(T_flange_tcp)
        config = arm.configuration(q_start)
        joints = np.empty((n + 1, 6))
        q = q_start
        for k, sk in enumerate(s):
            q_next = arm.inverse_near(path.pose(float(sk)) @ T_tcp_flange, config, q)
            joints[k] = q = q if q_next is None else q_next
        tcp = np.array([path.position(float(sk)) for sk in s])
        flange = flange_jacobians(arm, joints)
        target = T_flange_tcp[:3, 3] if p_flange_target is None else p_flange_target
        plan = cls(tcp, s, joints, point_jacobians(flange, joints, arm, target), T_flange_tcp)
        if model is not None:
            plan.feed_forward = FeedForward(model, joints, s, flange)
        return plan

    def locate(self, T_base_flange: NDArray[np.float64]) -> float:
        """The arc length of the planned TCP nearest this flange pose (searching forward)."""
        p = T_base_flange[:3, :3] @ self.T_flange_tcp[:3, 3] + T_base_flange[:3, 3]
        lo, hi = max(self.index - 2, 0), min(self.index + 40, len(self.s_m) - 1)
        d = np.linalg.norm(self.tcp_m[lo : hi + 1] - p, axis=1)
        i = lo + int(np.argmin(d))
        self.index = i
        j = min(i + 1, len(self.s_m) - 1)
        seg = self.tcp_m[j] - self.tcp_m[i]
        length = float(seg @ seg)
        f = 0.0 if length == 0.0 else min(1.0, max(0.0, float((p - self.tcp_m[i]) @ seg) / length))
        return float(self.s_m[i] + f * (self.s_m[j] - self.s_m[i]))


@dataclass
class _Record:
    """What the runner keeps of each cycle."""

    periods: deque[float] = field(default_factory=lambda: deque(maxlen=RECORD_LIMIT))
    compute: deque[float] = field(default_factory=lambda: deque(maxlen=RECORD_LIMIT))
    latency: deque[float] = field(default_factory=lambda: deque(maxlen=RECORD_LIMIT))
    errors: deque[float] = field(default_factory=lambda: deque(maxlen=RECORD_LIMIT))
    path_s: list[float] = field(default_factory=list)
    corrections: list[NDArray[np.float64]] = field(default_factory=list)


class RealtimeRunner:
    """One armed loop: a tracker subscription, the law, the driver's cycle handler."""

    def __init__(
        self,
        bus: Bus,
        robot: DeviceId,
        request: RealtimeStart,
        arm: SerialArm | None,
        on_event: Callable[[str, str], None],
    ) -> None:
        self.bus = bus
        self.robot = robot
        self.request = request
        self.arm = arm
        self._on_event = on_event
        T_world_base = matrix_of(request.T_world_base)
        self.law = PathCompensation(
            request.config, np.linalg.inv(T_world_base), matrix_of(request.T_flange_target)
        )
        self._measurements: deque[tuple[Measurement, float]] = deque(maxlen=256)
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._plan: PathPlan | None = None
        self._identified: list[ReversalModel] = []
        self._record = _Record()
        self._last_t: float | None = None
        self.cycles = 0
        self.stale_cycles = 0
        self.dropped = 0
        self.dropped_states = 0  # states the publisher could not send
        self.stopped: str | None = None
        self._latest: tuple[CycleOutput, float] | None = None  # this cycle's, for the publisher
        self._seq = 0
        tracker = DeviceId("tracker", request.tracker)
        self._samples = bus.queue(
            bus.keys.state(tracker), TrackerSample, capacity=2048, on_drop=self._drop
        )
        self._publisher = bus.publisher(bus.keys.realtime(robot), STREAM)
        self._threads = [
            threading.Thread(target=self._read, name=f"{robot} realtime reader", daemon=True),
            threading.Thread(target=self._publish, name=f"{robot} realtime state", daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    # -- the path under way -----------------------------------------------------------------
    def follow(
        self, path: ToolPath, T_flange_tcp: NDArray[np.float64], q_start: NDArray[np.float64]
    ) -> None:
        """A path motion starts: sample it for the feed-forward and for the record (it needs
        the driver's nominal arm; without one the loop runs without a plan)."""
        if self.arm is None:
            return
        target = matrix_of(self.request.T_flange_target)[:3, 3]
        plan = PathPlan.sample(
            self.arm, path, T_flange_tcp, q_start, self.request.feed_forward, target
        )
        with self._lock:
            self._plan = plan

    def path_done(self) -> None:
        """The path ended: identify the backlash model from its record (without
        feed-forward), for the summary."""
        with self._lock:
            plan, self._plan = self._plan, None
            record = self._record
            path_s, corrections = record.path_s, record.corrections
            record.path_s, record.corrections = [], []
        if not (self.request.record and plan is not None and len(path_s) > 100):
            return
        model = identify(
            np.asarray(path_s), np.asarray(corrections), plan.joints, plan.s_m, plan.jacobians
        )
        if model.events:
            self._identified.append(model)

    # -- threads ------------------------------------------------------------------------------
    def _drop(self, reason: str, detail: str) -> None:
        """A tracker sample that did not decode (garbage, out of range, oversized)."""
        self.dropped += 1

    def _read(self) -> None:
        """Decode the tracker's samples of the loop's target into measurements; what cannot
        be one is dropped and counted, and the reader goes on (a stale stream holds, then
        stops the path: `cell.realtime`)."""
        target = self.request.target
        while not self._stopping.is_set():
            try:
                sample = self._samples.get(0.1)
            except DeadlineError:
                continue
            except QueueOverflowError as exc:
                self.dropped += exc.dropped
                continue
            except Exception:
                if self._stopping.is_set():
                    return
                self.dropped += 1
                continue
            if sample.status != "ok" or sample.target != target:
                continue
            position = sample.position
            if position is None:
                continue
            if not all(math.isfinite(v) and abs(v) <= MAX_POSITION_M for v in position):
                self.dropped += 1  # no point of the cell: garbage that decoded
                continue
            rotation = None
            if sample.T_world_reflector is not None and self.request.config.rotation:
                rotation = matrix_of(sample.T_world_reflector)[:3, :3]
            measurement = Measurement(sample.t_s, np.array(position, dtype=float), rotation)
            with self._lock:
                self._measurements.append((measurement, time.monotonic()))

    def _publish(self) -> None:
        """The loop's state at 50 Hz, built here from the newest cycle's output (the cycle
        itself builds no message)."""
        published = None
        while not self._stopping.wait(PUBLISH_PERIOD_S):
            latest = self._latest
            if latest is None or latest is published:
                continue
            published = latest
            try:
                self._publisher.put(self._state(*latest))
            except Exception:
                if self._stopping.is_set():
                    return
                self.dropped_states += 1

    def _state(self, out: CycleOutput, t_s: float) -> RealtimeState:
        error = float(np.linalg.norm(out.error_m))
        self._seq += 1
        return RealtimeState(
            seq=self._seq - 1,
            t_s=t_s,
            state=out.state.value,
            error_m=_v(out.error_m),
            error_norm_m=min(error, 1.0),
            path_mode=out.path_mode,
            correction_m=_v(out.translation_m),
            correction_rad=_v(out.rotation_rad),
            feed_forward_m=_v(out.feed_forward_m),
            override=min(max(out.override, 0.0), 1.0),
            age_s=min(out.age_s, 1e6) if math.isfinite(out.age_s) else None,
            cycles=self.cycles,
            stale_cycles=self.stale_cycles,
            dropped_samples=self.dropped,
        )

    # -- the cycle (driver thread) --------------------------------------------------------------
    def cycle(self, cycle: RobotCycle) -> Correction | None:
        """The driver's cycle handler: measurements in, the cumulative correction out."""
        started = time.monotonic()
        with self._lock:
            pending = list(self._measurements)
            self._measurements.clear()
            plan = self._plan
        law = self.law
        for measurement, _ in pending:
            law.observe(measurement)
        planned = cycle.T_base_flange_planned
        if planned is None:
            planned = cycle.T_base_flange
        ff_m = ff_rad = None
        s = None
        if plan is not None:
            s = plan.locate(planned)
            if plan.feed_forward is not None and cycle.joints_planned_rad is not None:
                ff_m, ff_rad = plan.feed_forward.update(s, cycle.joints_planned_rad)
        out = law.step(Cycle(cycle.t_s, planned, feed_forward_m=ff_m, feed_forward_rad=ff_rad))
        done = time.monotonic()
        record = self._record
        self.cycles += 1
        if self._last_t is not None:
            record.periods.append(started - self._last_t)
        self._last_t = started
        record.compute.append(done - started)
        if out.measurements:
            newest = max(m.t_s for m, _ in pending)
            record.latency.append(done - newest)
            record.errors.append(float(np.linalg.norm(out.error_m)))
        if out.state is LoopState.HOLD:
            self.stale_cycles += 1
        if plan is not None and s is not None and self.request.record:
            record.path_s.append(s)
            record.corrections.append(out.translation_m - out.feed_forward_m)
        stop = out.state is LoopState.STOP
        if stop and self.stopped is None:
            self.stopped = (
                f"no tracker measurement for {out.age_s:.3f} s (beam broken or tracker lost)"
            )
        self._latest = (out, cycle.t_s)
        return Correction(out.translation_m, out.rotation_rad, out.override, stop)

    # -- the end --------------------------------------------------------------------------------
    def close(self, late_cycles: int, why: str | None = None) -> RealtimeSummary:
        """Stop the threads and the subscription; what the loop did. ``why``: the loop was
        disarmed from the robot's side (the lease ended, the e-stop), which the summary
        says as the loop's stop."""
        if why is not None and self.stopped is None:
            self.stopped = f"the robot disarmed the loop: {why}"
        self._stopping.set()
        for thread in self._threads:
            thread.join(1.0)
        self._samples.close()
        record = self._record
        errors = np.asarray(record.errors, dtype=float)
        identified = combine(self._identified) if self._identified else None
        return RealtimeSummary(
            cycles=self.cycles,
            late_cycles=late_cycles,
            stale_cycles=self.stale_cycles,
            dropped_samples=self.dropped,
            error_rms_m=float(np.sqrt(np.mean(errors**2))) if len(errors) else 0.0,
            error_p95_m=float(np.percentile(errors, 95)) if len(errors) else 0.0,
            error_max_m=float(errors.max()) if len(errors) else 0.0,
            period_s=percentiles(list(record.periods)),
            compute_s=percentiles(list(record.compute)),
            latency_s=percentiles(list(record.latency)),
            stopped=self.stopped,
            identified=identified,
        )


def _v(a: NDArray[np.float64]) -> tuple[float, float, float]:
    """A loop's vector for its state message, within the message's ±1 (m or rad)."""
    return (_clip(a[0]), _clip(a[1]), _clip(a[2]))


def _clip(x: float) -> float:
    return min(max(float(x), -1.0), 1.0)


class RealtimeService:
    """The robot agent's ``move_path``, ``realtime_start`` and ``realtime_stop`` commands.

    A driver without a real-time cycle (no ``set_cycle_handler``) refuses them with a
    message that says so; the loop needs the driver's nominal arm (``arm``) only for the
    feed-forward. A path is a motion as `RobotAgent`'s others: it needs the cell's lease and
    the e-stop clear, and the agent's watchdog watches its heartbeat. Arming the loop needs
    them too, since it corrects the robot at rest as well; the agent disarms it (`disarm`)
    when that lease ends or goes silent, its holder vanishes or the e-stop is raised, and
    the next ``realtime_stop`` answers with the summary, saying why. ``realtime_stop`` needs
    no lease: like ``stop``, anyone may end the corrections.
    """

    def __init__(
        self,
        agent: RobotAgent,
        driver: object,
        joints: Callable[[], NDArray[np.float64] | None],
    ) -> None:
        self.agent = agent
        self.driver = driver
        self._joints = joints
        self._runner: RealtimeRunner | None = None
        self._armed_by: str | None = None
        self._ended: RealtimeSummary | None = None  # disarmed by the robot, not yet asked for
        self._late_at_start = 0
        self._lock = threading.Lock()
        agent.serve("move_path", self._move_path)
        agent.serve("realtime_start", self._start)
        agent.serve("realtime_stop", self._stop)

    @property
    def armed_by(self) -> str | None:
        """The lease that armed the loop, while it is armed."""
        return self._armed_by

    def _realtime_driver(self, what: str) -> Any:
        if not hasattr(self.driver, "set_cycle_handler"):
            raise DriverError(
                ErrorCode.INVALID,
                f"{what} refused: the {type(self.driver).__name__} of {self.agent.device} has "
                "no real-time correction cycle (RSI, EGM or the simulated robot have one)",
            )
        return self.driver

    def _start(self, request: RealtimeStart, context: CommandContext) -> Ack:
        driver = self._realtime_driver("realtime_start")
        self.agent.refuse_during_estop("realtime_start")
        lease = self.agent.authorise(request.lease, "realtime_start")
        arm = getattr(driver, "arm", None)
        if request.feed_forward is not None and arm is None:
            raise DriverError(
                ErrorCode.INVALID,
                f"feed-forward needs the robot's nominal kinematics, which the "
                f"{type(driver).__name__} does not give",
            )
        with self._lock:
            self._close_runner()
            self._ended = None
            runner = RealtimeRunner(
                self.agent.bus, self.agent.device, request, arm, self.agent.driver_event
            )
            self._runner = runner
            self._armed_by = lease.id
            self._late_at_start = driver.late_cycles
            driver.set_cycle_handler(runner.cycle)
        mode = "path" if request.config.mode == "path" else "position"
        return Ack(detail=f"real-time loop armed ({mode} error, tracker/{request.tracker})")

    def _stop(self, request: Empty, context: CommandContext) -> RealtimeSummary:
        with self._lock:
            summary = self._close_runner()
            if summary is None:
                summary, self._ended = self._ended, None
        if summary is None:
            raise DriverError(ErrorCode.INVALID, "realtime_stop: no real-time loop is armed")
        return summary

    def disarm(self, why: str) -> None:
        """End the loop from the robot's side; the next ``realtime_stop`` gets its summary."""
        with self._lock:
            summary = self._close_runner(why)
            if summary is None:
                return
            self._ended = summary
        self.agent.event(f"real-time loop disarmed: {why}", "warning", "realtime")

    def _close_runner(self, why: str | None = None) -> RealtimeSummary | None:
        runner, self._runner = self._runner, None
        self._armed_by = None
        if runner is None:
            return None
        driver = self.driver
        driver.set_cycle_handler(None)  # type: ignore[attr-defined]
        late = driver.late_cycles - self._late_at_start  # type: ignore[attr-defined]
        return runner.close(late, why)

    def _move_path(self, request: MovePath, context: CommandContext) -> MotionResult:
        driver = self._realtime_driver("move_path")
        self.agent.refuse_during_estop("move_path")
        self.agent.authorise(request.lease, "move_path")
        try:
            path = request.path.to_path()
        except ValueError as exc:
            raise DriverError(ErrorCode.BAD_REQUEST, f"move_path: {exc}") from None
        T_flange_tcp = matrix_of(request.T_flange_tcp)
        runner = self._runner
        joints = self._joints()
        if runner is not None and runner.arm is not None and joints is not None:
            runner.follow(path, T_flange_tcp, joints)
        try:
            with self.agent.motion():
                done = driver.move_path(
                    path,
                    T_flange_tcp,
                    speed_mps=request.speed_mps,
                    accel_mps2=request.accel_mps2,
                    deadline=context.deadline,
                )
        finally:
            if runner is not None:
                runner.path_done()
        return MotionResult(
            T_base_flange=pose_model(done.T_base_flange),
            joints_rad=done.joints_rad,
            duration_s=max(done.duration_s, 0.0),
        )

    def close(self) -> None:
        with self._lock:
            self._close_runner()
