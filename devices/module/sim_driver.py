"""A simulated passive module: its brake from the PLC, its Capto following the robot's chuck.

The module agent is the only writer of its Capto's true pose, ``sim/body/<id>.capto``
(docs/simulation.md). While the robot's chuck holds it (the robot agent's truth says so),
it follows the chuck's seat, ``sim/body/chuck.capto``, at every pose the robot publishes
(250 Hz while it moves) through `devices.sim.modules.SimModule`'s friction and brake, and
publishes in its own truth the wrench it puts on the chuck and its contact law; the robot
agent solves that law with the robot's compliance in each of its ticks. The brake follows
the PLC agent's applied ``unlock.<id>`` output; the docked and locked sensors go to the PLC
agent's inputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from cell.bus import Bus, DeadlineError
from cell.celldesc import CellDescription
from cell.protocol import BodyPose, DeviceId, SimPlcTruth, SimRobotTruth
from devices.agent import EventSink
from devices.module.driver import ModuleStatus
from devices.poses import matrix_of
from devices.sim.end_effector import CHUCK_ACTUATION_S
from devices.sim.modules import SimModule, contact_message, module_params
from devices.sim.truth import resolve_truth, with_seed
from devices.simdriver import SimDriver

__all__ = ["IDLE_PERIOD_S", "SimModuleDriver"]

IDLE_PERIOD_S = 0.02
"""The brake and the sensors are updated at least this often (50 Hz) without chuck poses."""
MAX_FOLLOW_DT_S = 0.1  # a longer gap between chuck poses counts as this long for friction


class SimModuleDriver(SimDriver[Callable[[], None]]):
    """The `ModuleDriver` of a simulated hexapod or pogo stick."""

    worker = "body"

    def __init__(self, bus: Bus, device: DeviceId, cell: CellDescription) -> None:
        super().__init__(bus, device, cell)
        self.kind = cell.module(device.id).kind
        link = self.link
        self._chuck = link.watch_body("chuck.capto")
        self._robot = link.watch_truth(DeviceId("robot", cell.robot.id), SimRobotTruth)
        self._plc = link.watch_truth(DeviceId("plc", cell.plc.id), SimPlcTruth)
        self._body = link.body(f"{device.id}.capto")
        self._truth = link.truth()
        self._serve()

    def open(self, on_change: Callable[[], None], on_event: EventSink | None = None) -> None:
        """The protocol's ``open``, its parameters by their names (`SimDriver.open`)."""
        super().open(on_change, on_event)

    def _build(self, seed: int) -> None:
        truth = resolve_truth(with_seed(self.cell, seed))
        travel = self.cell.module(self.device.id).travel_range
        self.module = SimModule(
            self.device.id,
            self.kind,
            truth.T_world_module_capto[self.device.id],
            seed,
            module_params(self.kind, self.cell.sim.errors.module_spring_back),
            travel=(*travel.position_m, *travel.rotation_rad),
        )
        self._t0 = time.monotonic()
        self._chuck_seq: int | None = None
        self._chuck_t: float | None = None
        self._force, self._torque = np.zeros(3), np.zeros(3)

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self._on_update()

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                chuck = self._chuck.wait_newer(self._chuck_seq, IDLE_PERIOD_S)
            except DeadlineError:
                chuck = None
            with self._lock:
                before = self.status()
                self._step(chuck)
                self._publish_truth()
                after = self.status()
            if after != before:
                self._on_update()

    def _step(self, chuck: BodyPose | None) -> None:
        module, link = self.module, self.link
        if chuck is not None:
            fresh = chuck.seq != self._chuck_seq and chuck.seed in (None, link.seed)
            self._chuck_seq = chuck.seq
            chuck = chuck if fresh else None
        t = time.monotonic() - self._t0
        plc = link.current(self._plc)
        module.command_unlock(bool(plc and plc.applied.get(f"unlock.{module.id}")), t)
        module.update_brake(t)
        robot = link.current(self._robot)
        if robot is None:
            return  # nothing known of the chuck yet: the module stays as it is
        held = robot.chuck_holds == module.id
        if held and chuck is not None:
            T_world_seat = matrix_of(chuck.T_world_body)
            if not module.docked:
                module.dock()
                dt = CHUCK_ACTUATION_S  # the taper pulls it in as the chuck clamps
                self._on_event("info", f"docked: the chuck clamped on {module.id}")
            else:
                dt = min(max(chuck.t_s - (self._chuck_t or chuck.t_s), 0.0), MAX_FOLLOW_DT_S)
            self._chuck_t = chuck.t_s
            self._force, self._torque = module.follow(T_world_seat, dt)
        elif not held and module.docked:
            module.undock()
            self._chuck_t = None
            self._force, self._torque = np.zeros(3), np.zeros(3)
            self._on_event("info", f"released: the chuck let go of {module.id}")

    def _publish_truth(self, force: bool = False) -> None:
        module = self.module
        T = module.matrix
        self._body.publish(T, force)
        self._truth.publish(
            force,
            module=module.id,
            docked=module.docked,
            locked=module.locked,
            sensors={f"docked.{module.id}": module.docked, f"locked.{module.id}": module.locked},
            force_N=tuple(float(v) for v in self._force),
            torque_Nm=tuple(float(v) for v in self._torque),
            at_m=tuple(float(v) for v in T[:3, 3]),
            wind_up_m=float(np.linalg.norm(module.wind_up[:3])),
            contact=contact_message(module.contact()) if module.docked else None,
        )

    def status(self) -> ModuleStatus:
        return ModuleStatus(locked=self.module.locked, docked=self.module.docked)
