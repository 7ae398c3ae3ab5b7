"""The simulated PLC: the EtherCAT master of `devices.sim.plc`, stepped in batches.

The PLC keeps its cycle semantics in simulated time (1 ms by default: watchdogs, working
counter, the program scan every cycle) but runs them in batches every 10 ms of wall-clock
time, so that an idle PLC costs little CPU. Its plant is the rest of the simulated cell on
the bus (docs/simulation.md): the sensors that the robot and module agents publish as
their truth (chuck clamped, pre-pressure, depth reached, docked and locked) enter the I/O
terminal's inputs; the tracker's samples and the robot's state enter the tracker slave and
the EL6695 bridge, as seed 004 sec. 3 has them; and the PLC agent publishes what the
terminal drives on every output (``sim/state/plc/<id>``), which the robot and module agents
act on.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np

from cell.bus import Bus
from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.protocol import (
    DeviceId,
    ErrorCode,
    RobotState,
    SimModuleTruth,
    SimRobotTruth,
    TrackerSample,
)
from devices.agent import DriverError, EventSink
from devices.plc.driver import PlcImage
from devices.poses import matrix_of
from devices.sim.plc import InterlockError, SimPlc
from devices.sim.tracker import TrackerReading, TrackerStatus
from devices.simdriver import SimDriver

__all__ = ["BATCH_S", "SimPlcDriver"]

BATCH_S = 0.01
"""Wall-clock time between batches of PLC cycles."""
MAX_BATCH_S = 0.1  # a late thread runs at most this much simulated time at once, then slips

_TRACKER_STATUS = {
    "ok": TrackerStatus.OK,
    "beam_broken": TrackerStatus.BEAM_BROKEN,
    "out_of_angle": TrackerStatus.OUT_OF_ANGLE,
    "out_of_range": TrackerStatus.OUT_OF_RANGE,
    "acquiring": TrackerStatus.ACQUIRING,
    "no_target": TrackerStatus.NO_TARGET,
    "stopped": TrackerStatus.NO_TARGET,  # no measurement reaches the slave
}


class SimPlcDriver(SimDriver[Callable[[], None]]):
    """The `PlcDriver` of the simulated cell."""

    worker = "cycles"

    def __init__(self, bus: Bus, device: DeviceId, cell: CellDescription) -> None:
        super().__init__(bus, device, cell)
        link = self.link
        self._robot_truth = link.watch_truth(DeviceId("robot", cell.robot.id), SimRobotTruth)
        self._module_truths = [
            link.watch_truth(DeviceId("module", m.id), SimModuleTruth) for m in cell.modules
        ]
        keys = bus.keys
        self._tracker = bus.latest(keys.state(DeviceId("tracker", cell.tracker.id)), TrackerSample)
        self._robot = bus.latest(keys.state(DeviceId("robot", cell.robot.id)), RobotState)
        self._truth = link.truth()
        self._serve()

    def open(self, on_change: Callable[[], None], on_event: EventSink | None = None) -> None:
        """The protocol's ``open``, its parameters by their names (`SimDriver.open`)."""
        super().open(on_change, on_event)

    def _build(self, seed: int) -> None:
        self.plc = SimPlc([m.id for m in self.cell.modules], self.cell.plc.cycle_ms / 1e3, seed)
        self._io_inputs = set(self.plc.input_names)
        self._latched: dict[str, int] = {}
        self._last_step = time.monotonic()

    def reset(self, seed: int) -> None:
        """A new cell from ``seed``, outputs off. A latched e-stop stays latched: resetting
        the simulation is not resetting the e-stop, which only the PLC's panel does."""
        with self._lock:
            latched = self.plc.estop_reason if self.plc.estop_active else None
            self._build(seed)
            if latched is not None:
                self.plc.estop(True, latched)
            self._publish_truth(force=True)
        self._on_update()

    def _run(self) -> None:
        while not self._stopping.wait(BATCH_S):
            with self._lock:
                now = time.monotonic()
                elapsed = min(now - self._last_step, MAX_BATCH_S)
                self._last_step = now
                self._plant()
                self.plc.step(elapsed)
                self._publish_truth()
                events = list(self.plc.events)
                self.plc.events.clear()
            for event in events:
                self._on_event("warning", event.message)
            self._on_update()

    def _plant(self) -> None:
        """The rest of the cell enters the slaves: sensors, the tracker, the robot."""
        plc = self.plc
        link = self.link
        truths: list[SimRobotTruth | SimModuleTruth | None] = [
            link.current(self._robot_truth),
            *(link.current(latest) for latest in self._module_truths),
        ]
        for truth in truths:
            if truth is None:
                continue
            for name, value in truth.sensors.items():
                if name in self._io_inputs:
                    plc.set_input(name, value)
        sample = self._tracker.latest()
        if sample is not None and self._latched.get("tracker") != sample.seq:
            self._latched["tracker"] = sample.seq
            plc.latch_tracker(_reading(sample))
        state = self._robot.latest()
        if state is not None and self._latched.get("robot") != state.seq:
            self._latched["robot"] = state.seq
            plc.set_robot_state(
                moving=state.moving, settled=state.settled, joints_rad=state.joints_rad
            )

    def _publish_truth(self, force: bool = False) -> None:
        plc = self.plc
        self._truth.publish(
            force, applied=dict(plc.applied_outputs()), robot_enabled=plc.robot_enabled
        )

    # -- the controller's side -----------------------------------------------------------------
    def image(self) -> PlcImage:
        with self._lock:
            image = self.plc.process_image()
        inputs = {k: bool(v) for k, v in image.inputs.items() if k in self._io_inputs}
        return PlcImage(
            cycle=image.cycle,
            t_s=time.monotonic(),
            slaves=image.slaves,
            working_counter=image.wkc,
            expected_working_counter=image.expected_wkc,
            inputs=inputs,
            outputs=image.outputs,
            estop=image.estop,
            estop_reason=image.estop_reason,
            faults=image.faults,
        )

    def set_outputs(self, outputs: Mapping[str, bool]) -> int:
        with self._lock:
            try:
                self.plc.request_outputs(outputs)
            except InterlockError as exc:
                code = ErrorCode.ESTOP if self.plc.estop_active else ErrorCode.INTERLOCK
                raise DriverError(code, f"{exc.output}: {exc.reason}") from None
            except (KeyError, TypeError) as exc:
                raise DriverError(ErrorCode.BAD_REQUEST, str(exc.args[0])) from None
            self._publish_truth(force=True)
            cycle = self.plc.process_image().cycle
        self._on_update()
        return cycle

    def estop(self, active: bool, reason: str) -> None:
        with self._lock:
            self.plc.estop(active, reason)
            still = self.plc.estop_active
            why = self.plc.estop_reason
            self._publish_truth(force=True)
        self._on_update()
        if not active and still:
            raise DriverError(ErrorCode.ESTOP, f"the e-stop stays active: {why}")


def _reading(sample: TrackerSample) -> TrackerReading:
    """A tracker sample as the measurement slave latches it."""
    status = _TRACKER_STATUS.get(sample.status, TrackerStatus.NO_TARGET)
    if status is not TrackerStatus.OK:
        return TrackerReading(status, sample.t_s, sample.target)
    if sample.T_world_reflector is not None:
        pose = Pose.from_matrix_unchecked(matrix_of(sample.T_world_reflector))
        return TrackerReading(status, sample.t_s, sample.target, pose, pose.position)
    position = np.asarray(sample.position_m, dtype=float)
    return TrackerReading(status, sample.t_s, sample.target, position_m=position)
