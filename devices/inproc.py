"""The simulated cell answered in this process: `cell.clients` on the pure `SimWorld`.

`SimCellClients` gives the controller the `cell.clients.CellClients` API, with the same
typed errors, answered by `devices.sim.world.SimWorld` stepped in simulated time: waiting
(a motion, a settle time, a measurement window) advances the world, so a run is
deterministic for a seed and runs several times faster than real time. There is no bus
and there are no agent processes; the controller itself is unchanged (it never imports
`devices`). The benchmarks (`cell bench adjust`, `cell bench drill`) and the controller's
tests use it through `connect_inproc`; `cell execute` reaches agents on a bus instead.
Faults are injected with `lose` and `press_estop`; the beam with the world's own
`tracker.break_beam`.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cell.celldesc import CellDescription, load_cell
from cell.clients import (
    BeamBroken,
    DeviceDeadline,
    DeviceError,
    DeviceLost,
    DeviceRefused,
    EStopActive,
)
from cell.controller.connection import ConnectedCell
from cell.geometry import Pose
from cell.kinematics import KinematicsError
from cell.path import ToolPath
from cell.pose_model import PoseModel
from cell.protocol import (
    MotionResult,
    ProcessImage,
    RobotState,
    TrackerMeasurement,
    TrackerSample,
)
from cell.uncertainty import TrackerModel
from devices.sim.plc import InterlockError
from devices.sim.robot import RobotBusyError, SimRobot
from devices.sim.smr import SmrSite
from devices.sim.tracker import TrackerReading, uncertainty_model
from devices.sim.truth import SimWorldError
from devices.sim.world import REFLECTOR, ROBOT_TICK_S, SMR, SimWorld

if TYPE_CHECKING:
    from cell.bus import BusOptions

REST_TIMEOUT_S = 30.0


class SimClock:
    """The world's simulated time: sleeping steps the whole cell."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def now(self) -> float:
        return self.world.t_s

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            self.world.step(seconds)


@dataclass
class Faults:
    """Injected faults: devices that are gone, and the e-stop."""

    lost: set[str] = field(default_factory=set)
    estop: str | None = None
    listeners: list[Callable[[DeviceError], None]] = field(default_factory=list)

    def raise_for(self, device: str) -> None:
        if device in self.lost:
            raise DeviceLost(device, "lost", "its liveliness token vanished")
        if self.estop is not None and device != "tracker/t1":
            raise EStopActive("plc/p1", "estop", f"e-stop active: {self.estop}")


_STATUS = {"ok", "beam_broken", "out_of_angle", "out_of_range", "stopped"}


def _sample(reading: TrackerReading, seq: int, target: str) -> TrackerSample:
    status = reading.status.value if reading.status.value in _STATUS else "beam_broken"
    if target == SMR:
        p = reading.position_m if reading.ok else None
        return TrackerSample(
            seq=seq,
            t_s=reading.t_s,
            target=SMR,
            mode="3dof",
            status="ok" if p is not None else status,
            position_m=None if p is None else (float(p[0]), float(p[1]), float(p[2])),
            reason=reading.reason,
        )
    ok = reading.ok and reading.pose is not None
    return TrackerSample(
        seq=seq,
        t_s=reading.t_s,
        target=REFLECTOR,
        mode="6dof",
        status="ok" if ok else status,
        T_world_reflector=PoseModel.from_pose(reading.pose) if ok and reading.pose else None,
        reason=reading.reason,
    )


class Tracker:
    def __init__(self, cell: SimCellClients) -> None:
        self._cell = cell
        self._seq = 0
        self.device = f"tracker/{cell.description.tracker.id}"

    def latest(self) -> TrackerSample | None:
        self._cell.faults.raise_for(self.device)
        reading = self._cell.world.latest_reading
        if reading is None:
            return None
        self._seq = max(self._seq, round(reading.t_s * 1000))
        return _sample(reading, self._seq, self._target(reading))

    def _target(self, reading: TrackerReading) -> str:
        return SMR if reading.target == SMR else REFLECTOR

    def measure(
        self,
        *,
        samples: int | None = None,
        window_s: float | None = None,
        min_samples: int = 1,
        timeout_s: float = 5.0,
    ) -> TrackerMeasurement:
        self._cell.faults.raise_for(self.device)
        world = self._cell.world
        world.take_readings()  # only samples taken after the request
        world.step(window_s if window_s is not None else (samples or 1) / 100.0)
        readings = world.take_readings()
        batch = [_sample(r, i, self._target(r)) for i, r in enumerate(readings)]
        if not batch:
            raise DeviceDeadline(self.device, "deadline", "no samples in the window")
        result = TrackerMeasurement.from_samples(batch)
        if result.n < min_samples:
            last = next((r for r in reversed(readings) if not r.ok), readings[-1])
            raise BeamBroken(self.device, "beam_broken", last.reason or last.status.value)
        return result

    def record(self) -> Recording:
        """Every sample from now on (the world's readings, in order)."""
        self._cell.faults.raise_for(self.device)
        self._cell.world.take_readings()
        return Recording(self._cell)

    def uncertainty_model(self, timeout_s: float = 5.0) -> TrackerModel:
        self._cell.faults.raise_for(self.device)
        return uncertainty_model(self._cell.world.tracker.spec)

    def wait_ok(self, timeout_s: float) -> TrackerSample:
        self._cell.faults.raise_for(self.device)
        world = self._cell.world
        start = world.t_s

        def locked(w: SimWorld) -> bool:  # a sample taken from now on, as the agent's
            reading = w.latest_reading
            return reading is not None and reading.ok and reading.t_s > start

        if world.run_until(locked, timeout_s):
            sample = self.latest()
            assert sample is not None
            return sample
        reading = world.latest_reading
        reason = reading.reason if reading is not None else "no sample"
        raise BeamBroken(self.device, "beam_broken", f"not re-acquired: {reason}")

    def select_target(self, target: str, timeout_s: float = 5.0) -> None:
        """Track the reflector or the ball (``smr``); the tracker re-acquires (`wait_ok`)."""
        self._cell.faults.raise_for(self.device)
        if target not in (REFLECTOR, SMR):
            raise DeviceRefused(
                self.device, "no_target", f"no target {target!r}; targets: {REFLECTOR}, {SMR}"
            )
        self._cell.world.select_target(target)


class Recording:
    """`cell.clients.tracker.SampleRecording` on the world's readings."""

    def __init__(self, cell: SimCellClients) -> None:
        self._cell = cell
        self._samples: list[TrackerSample] = []
        self.garbled = self.overflowed = 0

    def take(self) -> list[TrackerSample]:
        readings = self._cell.world.take_readings()
        start = len(self._samples)
        self._samples += [
            _sample(r, start + i, SMR if r.target == SMR else REFLECTOR)
            for i, r in enumerate(readings)
        ]
        return list(self._samples)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


class Robot:
    def __init__(self, cell: SimCellClients) -> None:
        self._cell = cell
        self.device = f"robot/{cell.description.robot.id}"
        self.stops = 0
        self.tools: list[str] = []

    def _state_seq(self) -> int:
        return round(self._cell.world.t_s / ROBOT_TICK_S)

    def state(self) -> RobotState:
        self._cell.faults.raise_for(self.device)
        robot = self._cell.sim_robot
        q = tuple(float(v) for v in robot.joints_rad)
        return RobotState(
            seq=self._state_seq(),
            t_s=self._cell.world.t_s,
            T_base_flange=PoseModel.from_pose(robot.reported_flange_pose()),
            joints_rad=q,
            moving=robot.moving,
            settled=robot.settled,
        )

    def wait_state_after(self, t_or_seq: int, timeout_s: float) -> RobotState:
        while self._state_seq() <= t_or_seq:
            self._cell.world.step(ROBOT_TICK_S)
        return self.state()

    def _move(self, command: Callable[[], None], timeout_s: float) -> MotionResult:
        with self._cell.lock:
            return self._move_locked(command, timeout_s)

    def _move_locked(self, command: Callable[[], None], timeout_s: float) -> MotionResult:
        self._cell.faults.raise_for(self.device)
        world = self._cell.world
        robot = self._cell.sim_robot
        world.step(float(robot.latency.write_variable_s()))
        try:
            command()
        except KinematicsError as exc:
            code = "joint_limit" if "limit" in str(exc) else "unreachable"
            raise DeviceRefused(self.device, code, str(exc)) from exc
        except RobotBusyError as exc:
            raise DeviceRefused(self.device, "busy", str(exc)) from exc
        start = world.t_s

        def ended(w: SimWorld) -> bool:
            status = robot.motion
            return status is not None and status.phase in ("done", "stopped")

        if not world.run_until(ended, timeout_s):
            robot.stop()
            raise DeviceDeadline(self.device, "deadline", f"motion not done in {timeout_s} s")
        status = robot.motion
        assert status is not None
        if status.phase == "stopped":
            self._cell.faults.raise_for(self.device)
            why = status.fault or next(
                (e.message for e in reversed(world.events) if e.source in ("robot", "drill")),
                "the motion was stopped",
            )
            raise DeviceRefused(self.device, "stopped", why)
        world.step(float(robot.latency.read_position_s()))
        q = tuple(float(v) for v in robot.joints_rad)
        return MotionResult(
            T_base_flange=PoseModel.from_pose(robot.reported_flange_pose()),
            joints_rad=q,
            duration_s=world.t_s - start,
        )

    def move_l(
        self,
        T_base_flange: Pose,
        *,
        speed_mps: float,
        zone_m: float | None = None,
        timeout_s: float = 60.0,
    ) -> MotionResult:
        robot = self._cell.sim_robot
        return self._move(lambda: robot.move_l(T_base_flange, speed_mps=speed_mps), timeout_s)

    def move_path(
        self,
        path: ToolPath,
        T_flange_tcp: Pose,
        *,
        speed_mps: float,
        accel_mps2: float | None = None,
        timeout_s: float | None = None,
    ) -> MotionResult:
        """The TCP along ``path`` (base), as `cell.clients.Robot.move_path`."""
        robot = self._cell.sim_robot
        accel = {} if accel_mps2 is None else {"accel_mps2": accel_mps2}
        if timeout_s is None:
            timeout_s = 2.0 * path.length_m / speed_mps + 30.0
        return self._move(
            lambda: robot.move_path(path, speed_mps, T_flange_tcp.matrix, **accel), timeout_s
        )

    def move_j(
        self, T_base_flange: Pose, *, speed_mps: float, timeout_s: float = 60.0
    ) -> MotionResult:
        robot = self._cell.sim_robot
        fraction = min(1.0, max(0.05, speed_mps / 2.0))
        return self._move(lambda: robot.move_j(T_base_flange, speed_fraction=fraction), timeout_s)

    def stop(self) -> None:
        if self.device in self._cell.faults.lost:
            self._cell.faults.raise_for(self.device)
        with self._cell.lock:
            self.stops += 1
            world = self._cell.world
            world.robot.stop()
            world.run_until(lambda w: not w.robot.moving, REST_TIMEOUT_S)
        print(f"{self.device}: stopped", file=sys.stderr, flush=True)

    def soft_servo(self, active: bool, softness_percent: tuple[float, ...] | None = None) -> None:
        self._cell.faults.raise_for(self.device)
        robot = self._cell.sim_robot
        if active:
            softness = softness_percent or (70.0, 100.0, 100.0, 100.0, 100.0, 100.0)
            robot.soft_servo({axis + 1: value for axis, value in enumerate(softness)})
        else:
            robot.soft_servo_off()
        self._cell.world.step(robot.params.soft_servo_ramp_s)

    def set_tool(self, name: str, T_flange_tool: Pose, mass_kg: float = 0.0) -> None:
        self._cell.faults.raise_for(self.device)
        self.tools.append(name)


class Plc:
    def __init__(self, cell: SimCellClients) -> None:
        self._cell = cell
        self.device = f"plc/{cell.description.plc.id}"

    def image(self) -> ProcessImage:
        self._cell.faults.raise_for(self.device)
        world = self._cell.world
        raw = world.plc.process_image()
        inputs = {k: bool(v) for k, v in raw.inputs.items() if isinstance(v, bool)}
        outputs = {k: bool(v) for k, v in raw.outputs.items() if isinstance(v, bool)}
        return ProcessImage(
            seq=raw.cycle,
            t_s=world.t_s,
            inputs=inputs,
            outputs=outputs,
            estop=world.plc.estop_active,
        )

    def set_outputs(self, **outputs: bool) -> None:
        self._cell.faults.raise_for(self.device)
        try:
            self._cell.world.plc.request_outputs(outputs)
        except InterlockError as exc:
            raise DeviceRefused(self.device, "interlock", str(exc)) from exc
        self._cell.world.step(2 * self._cell.world.plc.cycle_s)

    def clamp_chuck(self) -> None:
        self.set_outputs(chuck_release=False)

    def release_chuck(self) -> None:
        self.set_outputs(chuck_release=True)

    def lock(self, module_id: str) -> None:
        self.set_outputs(**{f"unlock.{module_id}": False})

    def unlock(self, module_id: str) -> None:
        self.set_outputs(**{f"unlock.{module_id}": True})

    def spindle(self, on: bool) -> None:
        self.set_outputs(spindle_on=on)

    def feed(self, on: bool) -> None:
        self.set_outputs(drill_feed=on)

    def wait_input(self, name: str, value: bool, timeout_s: float) -> ProcessImage:
        def reached(w: SimWorld) -> bool:
            return bool(w.plc.process_image().inputs.get(name)) is value

        if not self._cell.world.run_until(reached, timeout_s):
            raise DeviceDeadline(
                self.device, "deadline", f"input {name} did not become {value} in {timeout_s} s"
            )
        return self.image()

    def estop(self) -> None:
        return None


class SimOperator:
    def __init__(self, cell: SimCellClients) -> None:
        self._cell = cell
        self.actions: list[tuple[str, str | None]] = []

    def mount_reflector(
        self, target: str, body: str | None, timeout_s: float = 5.0, index: int = 0
    ) -> None:
        self.actions.append(("mount_reflector", body))
        try:
            self._cell.world.mount_reflector(body, index=index)
        except SimWorldError as exc:
            raise DeviceRefused("sim/operator", "invalid", f"mount_reflector: {exc}") from exc

    def place_smr(
        self,
        body: str | None,
        feature: str = "",
        u: float = 0.0,
        v: float = 0.0,
        hole: str | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """The operator puts the ball on ``feature`` of ``body`` at (u, v); None takes it off."""
        self.actions.append(("place_smr", None if body is None else f"{body}.{feature}"))
        site = None if body is None else SmrSite(body, feature, u, v, hole)
        try:
            self._cell.world.place_smr(site)
        except SimWorldError as exc:
            raise DeviceRefused("sim/operator", "invalid", f"place_smr: {exc}") from exc

    def mount_tool(self, tool: str | None, timeout_s: float = 5.0) -> None:
        self.actions.append(("mount_tool", tool))
        self._cell.world.mount_tool(tool)


class SimCellClients:
    """The controller's view of the simulated cell, as `cell.clients.CellClients` gives it."""

    def __init__(self, world: SimWorld) -> None:
        if not isinstance(world.robot, SimRobot):
            raise TypeError(
                f"the in-process cell drives the simulated IRB4400 (SimRobot), "
                f"not a {type(world.robot).__name__}: build the world with SimWorld.from_cell"
            )
        self.world = world
        self.sim_robot: SimRobot = world.robot
        self.description = world.cell
        self.faults = Faults()
        self.lock = threading.RLock()  # the operator's Ctrl-C stops the robot from another thread
        self.tracker = Tracker(self)
        self.robot = Robot(self)
        self.plc = Plc(self)
        self.modules: dict[str, object] = {}
        self.sim: SimOperator | None = SimOperator(self)

    @classmethod
    def for_cell(
        cls, cell: CellDescription | None = None, seed: int | None = None
    ) -> SimCellClients:
        cell = cell or load_cell()
        if seed is not None:
            cell = cell.model_copy(update={"sim": cell.sim.model_copy(update={"seed": seed})})
        return cls(SimWorld.from_cell(cell))

    def on_fault(self, callback: Callable[[DeviceError], None]) -> None:
        self.faults.listeners.append(callback)

    def _report(self, error: DeviceError) -> None:
        for listener in self.faults.listeners:
            listener(error)

    def lose(self, device: str) -> None:
        """The device's agent vanished: every call to it fails, the watchdog hears of it."""
        self.faults.lost.add(device)
        self._report(DeviceLost(device, "lost", "its liveliness token vanished"))

    def press_estop(self, reason: str = "operator") -> None:
        self.faults.estop = reason
        self.world.plc.estop(True, reason)
        self._report(EStopActive("plc/p1", "estop", f"e-stop active: {reason}"))

    def check(self) -> None:
        return None

    def close(self) -> None:
        return None


class SimTruth:
    """`cell.simtruth.TruthMonitor` on the world: the true pose of each body by name."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def pose(self, body: str, timeout_s: float = 1.0) -> Pose:
        poses = self.world.body_poses()
        if body.endswith(".capto"):
            owner = body.removesuffix(".capto")
            if owner == "chuck":  # the seat of a male Capto, as clamped (agents: chuck.capto)
                return Pose.from_matrix_unchecked(self.world.end_effector.seat().copy())
            if f"module/{owner}" in poses:
                return poses[f"module/{owner}"]
            return poses[f"frame/{owner}/capto"]
        if body == "bushing":
            return poses["drill/bushing"]
        if body == "tcp":
            return poses["spindle/tcp"]
        if body == "base":
            return poses["robot/base"]
        if body == "reflector":
            return poses["reflector"]
        if f"frame/{body}" in poses:
            return poses[f"frame/{body}"]
        return poses[f"robot/{body}"]

    def holes(self) -> list[object]:
        return list(self.world.drilled_holes)

    def close(self) -> None:
        return None


@contextmanager
def connect_inproc(
    cell: CellDescription,
    *,
    bus: BusOptions | None = None,
    no_sim: bool = False,
    seed: int | None = None,
    runs_dir: Path | None = None,
    say: Callable[[str], None] = lambda text: None,
    events: object | None = None,
) -> Iterator[ConnectedCell]:
    """`cell.controller.connection.connect_cell` for the simulated cell in this process.

    ``events`` is an extra event sink (e.g. a fault injector); ``bus``, ``no_sim``
    and ``runs_dir`` are accepted for the same signature and ignored.
    """
    clients = SimCellClients.for_cell(cell, seed)
    say("simulated cell in this process, in simulated time (no agents, no bus)")
    yield ConnectedCell(
        clients,  # type: ignore[arg-type]
        SimTruth(clients.world),  # type: ignore[arg-type]
        events,  # type: ignore[arg-type]
        [],
        True,
        clock=SimClock(clients.world),
    )
