"""The simulated cell: one place that composes the robot, tracker, PLC, modules and drill.

`SimWorld` holds the truth of every body and steps them together in simulated time: the
PLC at its EtherCAT cycle (1 ms by default), the robot and everything it carries at the
robot's 4 ms tick, the tracker at its own sample rate. Each tick:

1. the PLC's outputs, as its I/O terminal drives them, act: the chuck opens or clamps
   (0.3 s), module brakes engage or release, the drill's spindle and feed run;
2. the robot steps; the world composes T_world_flange = T_world_base · T_base_flange (true)
   and, while the drill feeds, the drill's disturbance about the bushing (`devices.sim.drill`);
3. a docked module follows the chuck (or, locked, holds it), the pressure foot pushes back;
   their wrench goes to the robot (`set_external_wrench`, at the flange in base axes), the
   module's solved with the robot's compliance (`ContactCoupling`);
4. the tracker samples its selected target, the 6DOF reflector on whichever body carries
   it or the ball prism (SMR) on the site the operator placed it on (`devices.sim.smr`),
   with line of sight through the occluders, and the measurement enters the PLC's tracker
   slave;
5. the sensors (clamped, docked, locked, pre-pressure, depth) go to the PLC's inputs.

The true relations (T_world_base, the mounts, the chuck's clamp, the reflector's adapter,
module and frame locations, the bushing) are drawn from the cell description's nominal
values with `[sim.errors]` and the seed, or given in `[sim.truth]`: see
`devices.sim.truth.resolve_truth`.

The world is composed of parts the simulated agents share, so that one process and a cell
of agent processes obey the same rules: `devices.sim.end_effector` (what the robot carries:
chuck, mounts, drill, contacts), `devices.sim.reflector` (the reflector's mounting and the
line of sight), `devices.sim.modules`, `devices.sim.plc` and `devices.sim.tracker`. Here
they are wired in memory, in lockstep; docs/simulation.md says how the agents wire them
over the bus.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cell.celldesc import CellDescription, OccluderSpec
from cell.geometry import Pose
from cell.se3 import matrix_from_rotvec, rotvec_from_matrix
from devices.sim.drill import DrilledHole, DrillFrame, SimDrill
from devices.sim.end_effector import (
    CHUCK_ACTUATION_S,
    ROBOT_TICK_S,
    EndEffector,
    RobotModel,
    WrenchCoupling,
)
from devices.sim.modules import SimModule, module_params
from devices.sim.plc import SimPlc
from devices.sim.reflector import LineOfSight, ReflectorMount, mount_refusal
from devices.sim.seeding import rng_for
from devices.sim.smr import SmrSite, ball_centre, site_body, site_refusal
from devices.sim.tracker import SimTracker, TrackerReading, tracker_spec
from devices.sim.truth import ROBOT_MOUNTS, CellTruth, SimWorldError, resolve_truth

if TYPE_CHECKING:
    from devices.sim.robot import SimRobot

__all__ = [
    "CHUCK_ACTUATION_S",
    "READY_T_BASE_FLANGE",
    "REFLECTOR",
    "ROBOT_TICK_S",
    "SMR",
    "CellTruth",
    "RobotModel",
    "SimEvent",
    "SimWorld",
    "SimWorldError",
    "WrenchCoupling",
    "resolve_truth",
    "robot_at",
]

REFLECTOR, SMR = "reflector", "smr"
"""The tracker's two targets: the 6DOF reflector and the 1.5-inch ball prism."""

READY_T_BASE_FLANGE = Pose.from_quat([1.1, 0.0, 1.3], [0.0, 1.0, 0.0, 0.0])
"""Where `SimWorld.from_cell` starts the robot: above the work zone, tool down, flange x
along base +x, which in the default cell puts the reflector on c2 in the tracker's view."""


@dataclass(frozen=True)
class SimEvent:
    """Something the simulated cell did that an operator would notice."""

    t_s: float
    source: str
    message: str


def robot_at(cell: CellDescription, start: Pose = READY_T_BASE_FLANGE) -> SimRobot:
    """The simulated IRB4400 of the cell, seeded with ``cell.sim.seed``, standing at ``start``.

    ``[sim.robot]`` overrides fields of `RobotErrorParams` (lists for the per-axis ones).
    ``start`` is T_base_flange as the robot reports it, solved with its nominal model.
    """
    from cell.robots import robot_model
    from devices.sim.robot import SimRobot
    from devices.sim.robot_errors import RobotErrorParams

    overrides: dict[str, Any] = {
        k: tuple(v) if isinstance(v, list) else v for k, v in cell.sim.robot.items()
    }
    try:
        params = dataclasses.replace(RobotErrorParams(), **overrides)
    except TypeError as exc:
        known = ", ".join(f.name for f in dataclasses.fields(RobotErrorParams))
        raise SimWorldError(
            f"cell {cell.id!r}: [sim.robot] has a field RobotErrorParams does not know "
            f"({exc}); known fields: {known}"
        ) from exc
    except ValueError as exc:
        raise SimWorldError(f"cell {cell.id!r}: [sim.robot]: {exc}") from exc
    nominal = robot_model(cell.robot)
    probe = SimRobot(params, seed=cell.sim.seed, nominal=nominal)
    joints = probe.nominal.inverse(start, near=probe.joints_rad)
    return SimRobot(params, seed=cell.sim.seed, joints_rad=joints, nominal=nominal)


class SimWorld:
    """The whole simulated cell, stepped in simulated time; deterministic given the seed.

    ``robot`` is the simulated robot (its seed is its own); everything else draws from
    ``cell.sim.seed``. The world's frame is the tracker's. `from_cell` builds the world with
    the simulated IRB4400 of `devices.sim.robot`.
    """

    @classmethod
    def from_cell(cls, cell: CellDescription, start: Pose = READY_T_BASE_FLANGE) -> SimWorld:
        """The cell with the simulated IRB4400 (`robot_at`), seeded with ``cell.sim.seed``."""
        return cls(cell, robot_at(cell, start))

    def __init__(self, cell: CellDescription, robot: RobotModel) -> None:
        self.cell = cell
        self.truth = resolve_truth(cell)
        seed = cell.sim.seed
        self.robot = robot
        cycle_s = cell.plc.cycle_ms / 1e3
        ticks = ROBOT_TICK_S / cycle_s
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise SimWorldError(
                f"cell {cell.id!r}: plc.cycle_ms = {cell.plc.cycle_ms:g} must divide the "
                f"robot's {ROBOT_TICK_S * 1e3:g} ms tick (e.g. 0.5, 1, 2 or 4)"
            )
        self._cycles_per_tick = round(ticks)
        self.plc = SimPlc([m.id for m in cell.modules], cycle_s, seed)
        errors = cell.sim.errors
        self.tracker = SimTracker(
            tracker_spec(cell.tracker.model),
            seed,
            bias_scale=errors.tracker_bias,
            noise_scale=errors.tracker_noise,
        )
        self.modules = {
            m.id: SimModule(
                m.id,
                m.kind,
                self.truth.T_world_module_capto[m.id],
                seed,
                module_params(m.kind, errors.module_spring_back),
                travel=(*m.travel_range.position_m, *m.travel_range.rotation_rad),
            )
            for m in cell.modules
        }
        self.events: deque[SimEvent] = deque(maxlen=1000)
        self._rng = rng_for(seed, "world", "repeatability")
        self.end_effector = EndEffector(cell, self.truth, robot, self._rng, self._event)
        self._line_of_sight = LineOfSight(cell.sim.occluders)
        self._reflector = ReflectorMount(self.truth.T_capto_reflector.matrix)
        self._smr: SmrSite | None = None
        self._target = REFLECTOR
        self._cycle = 0
        self._pending_s = 0.0
        self._T_world_reflector: NDArray[np.float64] | None = None
        self._next_sample_index = 0
        self._robot_enabled = True
        self._sensors: dict[str, bool] = {}
        self._module_sensors = [
            (module, f"docked.{module_id}", f"locked.{module_id}")
            for module_id, module in self.modules.items()
        ]
        self.latest_reading: TrackerReading | None = None
        self._readings: deque[TrackerReading] = deque(maxlen=4096)
        if cell.sim.tool is not None:
            self.mount_tool(cell.sim.tool)
        if cell.sim.reflector_on is not None:
            self.mount_reflector(cell.sim.reflector_on, break_beam=False)
        self._write_sensors()

    # -- the parts --------------------------------------------------------------------------
    @property
    def frame(self) -> DrillFrame | None:
        return self.end_effector.frame

    @property
    def drill(self) -> SimDrill | None:
        return self.end_effector.drill

    @property
    def coupling(self) -> WrenchCoupling:
        return self.end_effector.coupling

    @property
    def drilled_holes(self) -> list[DrilledHole]:
        return self.end_effector.drilled_holes

    # -- time ----------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._cycle * self.plc.cycle_s

    def step(self, dt_s: float) -> None:
        """Advance the whole cell by ``dt_s`` seconds (whole PLC cycles; the rest is kept)."""
        if dt_s < 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s must be finite and ≥ 0, got {dt_s!r}")
        cycle_s = self.plc.cycle_s
        self._pending_s += dt_s
        cycles = math.floor(self._pending_s / cycle_s + 1e-9)
        self._pending_s -= cycles * cycle_s
        for _ in range(cycles):
            self._cycle += 1
            t = self.t_s
            self._actuate(t)
            if self._cycle % self._cycles_per_tick == 0:
                self._robot_tick(t)
            self._write_sensors()
            self.plc.step(cycle_s)

    def run_until(self, condition: Callable[[SimWorld], bool], timeout_s: float) -> bool:
        """Step in robot ticks until ``condition(world)`` holds; False on timeout."""
        end = self.t_s + timeout_s
        while self.t_s < end - 1e-9:
            if condition(self):
                return True
            self.step(ROBOT_TICK_S)
        return condition(self)

    # -- the plant ---------------------------------------------------------------------------
    def _actuate(self, t: float) -> None:
        """The I/O terminal's outputs act on the chuck and the module brakes."""
        applied = self.plc.applied_outputs()
        change = self.end_effector.actuate_chuck(
            t, applied["chuck_release"], self._captos, self._reflector.on
        )
        if change is not None:
            if change.released in self.modules:
                self.modules[change.released].undock()
            elif change.released == "reflector":
                self._reflector.on = None
                if self._target == REFLECTOR:
                    self.tracker.break_beam()
            if change.clamped is not None:
                module = self.modules[change.clamped]
                module.dock()
                module.follow(self.end_effector.held_capto(), CHUCK_ACTUATION_S)  # the taper
        for module_id, module in self.modules.items():
            module.command_unlock(applied[f"unlock.{module_id}"], t)
            module.update_brake(t)

    def _captos(self) -> dict[str, NDArray[np.float64]]:
        return {module_id: module.matrix for module_id, module in self.modules.items()}

    def _robot_tick(self, t: float) -> None:
        plc, end_effector = self.plc, self.end_effector
        enabled = plc.robot_enabled
        if self._robot_enabled and not enabled:
            self.robot.stop()
            self._event(t, "robot", "stopped: the PLC dropped its enable (e-stop, abort or bus)")
        self._robot_enabled = enabled
        self.robot.step(ROBOT_TICK_S)
        end_effector.update_flange()
        load = None
        held = end_effector.holds_module
        if held is not None:
            module = self.modules[held]
            module.follow(end_effector.held_capto(), ROBOT_TICK_S)
            load = module.contact()
        end_effector.apply_loads(t, load, plc.applied("spindle_on"), plc.applied("drill_feed"))
        plc.set_robot_state(
            moving=self.robot.moving, settled=self.robot.settled, joints_rad=self.robot.joints_rad
        )
        self._sample_tracker(t)

    # -- the tracker ------------------------------------------------------------------------
    def _target_matrix(self) -> NDArray[np.float64] | None:
        """The selected target's true pose (the ball's: its centre, world axes)."""
        if self._target == REFLECTOR:
            return self._reflector_matrix()
        p = self._smr_centre()
        if p is None:
            return None
        m = np.eye(4)
        m[:3, 3] = p
        return m

    def _smr_centre(self) -> NDArray[np.float64] | None:
        site = self._smr
        if site is None:
            return None
        body = site_body(site, self.cell)
        hole_xy, diameter = None, 6e-3
        if site.feature == "hole":
            assert self.cell.drill_frame is not None
            drilled = [h for h in self.drilled_holes if h.hole_id == site.hole]
            hole_xy = drilled[-1].entry_xy_m
            spec = next(h for h in self.cell.drill_frame.holes if h.id == site.hole)
            diameter = spec.diameter_m
        T_world_body = self._body_matrix(body)
        return ball_centre(site, T_world_body, hole_xy_m=hole_xy, hole_diameter_m=diameter)

    def _body_matrix(self, body: str) -> NDArray[np.float64]:
        if body == "frame":
            assert self.frame is not None
            return self.frame.T_world_frame.matrix
        if body == "bushing":
            return self.end_effector.bodies()["bushing"]
        if body in ("c1", "c2"):
            return self.end_effector.mount_matrix(body)
        owner = body.removesuffix(".capto")
        if owner in self.modules:
            return self.modules[owner].matrix
        assert self.frame is not None
        assert owner == self.frame.id
        return self.frame.T_world_capto.matrix

    def _reflector_matrix(self) -> NDArray[np.float64] | None:
        on = self._reflector.on
        if on is None:
            return None
        T_body_reflector = self._reflector.T_body_reflector
        if on in ("c1", "c2"):
            return self.end_effector.mount_matrix(on) @ T_body_reflector
        if on == "chuck":
            return self.end_effector.held_capto() @ T_body_reflector
        if on in self.modules:
            return self.modules[on].matrix @ T_body_reflector
        assert self.frame is not None
        return self.frame.T_world_capto.matrix @ T_body_reflector

    def _sample_tracker(self, t: float) -> None:
        previous, current = self._T_world_reflector, self._target_matrix()
        self._T_world_reflector = current
        rate = self.tracker.spec.sample_rate_hz
        while self._next_sample_index / rate <= t + 1e-12:
            t_sample = self._next_sample_index / rate
            self._next_sample_index += 1
            if t_sample < t - ROBOT_TICK_S:
                continue  # before the world started ticking
            self._take_sample(t_sample, t, previous, current)

    def _take_sample(
        self,
        t_sample: float,
        t_tick: float,
        previous: NDArray[np.float64] | None,
        current: NDArray[np.float64] | None,
    ) -> None:
        pose, velocity, line_of_sight = None, None, True
        if current is not None:
            T = current
            velocity = np.zeros(3)
            if previous is not None:
                f = 1.0 - (t_tick - t_sample) / ROBOT_TICK_S  # between the last two ticks
                T = np.eye(4)
                T[:3, 3] = previous[:3, 3] + f * (current[:3, 3] - previous[:3, 3])
                turn = rotvec_from_matrix(current[:3, :3] @ previous[:3, :3].T)
                T[:3, :3] = matrix_from_rotvec(f * turn) @ previous[:3, :3]
                velocity = (current[:3, 3] - previous[:3, 3]) / ROBOT_TICK_S
            pose = Pose.from_matrix_unchecked(
                T
            )  # a product of proper rotations; skip the 50 µs check
            line_of_sight = self._line_of_sight.clear(T[:3, 3])
        smr = self._target == SMR
        reading = self.tracker.sample(
            t_sample,
            pose,
            velocity,
            target=SMR if smr else self._reflector.on or "",
            line_of_sight=line_of_sight,
            smr=smr,
        )
        self.latest_reading = reading
        self._readings.append(reading)
        self.plc.latch_tracker(reading)

    def take_readings(self) -> list[TrackerReading]:
        """Every tracker reading since the last call, oldest first (the last 4096 at most)."""
        readings = list(self._readings)
        self._readings.clear()
        return readings

    # -- sensors -----------------------------------------------------------------------------
    def _write_sensors(self) -> None:
        """Sensors to the PLC's inputs, written only when they change."""
        now = list(self.end_effector.sensors().items())
        for module, docked, locked in self._module_sensors:
            now.append((docked, module.docked))
            now.append((locked, module.locked))
        for name, value in now:
            if self._sensors.get(name) is not value:
                self._sensors[name] = value
                self.plc.set_input(name, value)

    # -- operator actions ---------------------------------------------------------------------
    @property
    def reflector_on(self) -> str | None:
        return self._reflector.on

    @property
    def chuck_holds(self) -> str | None:
        """What the chuck clamps: a module id, ``drill``, ``reflector`` or None."""
        return self.end_effector.chuck.holds

    @property
    def target(self) -> str:
        """The target the tracker follows: ``reflector`` or ``smr``."""
        return self._target

    @property
    def smr_site(self) -> SmrSite | None:
        return self._smr

    def select_target(self, target: str) -> None:
        """Turn the tracker to the reflector or the ball (SMR): it re-acquires (a break)."""
        if target not in (REFLECTOR, SMR):
            raise SimWorldError(f"no target {target!r}; targets: {REFLECTOR}, {SMR}")
        if target != self._target:
            self._target = target
            self._T_world_reflector = None
            self.tracker.break_beam()

    def place_smr(self, site: SmrSite | None) -> None:
        """The operator puts the ball on ``site`` (None takes it away), from simulation truth.

        The operator carries the ball with the beam on it, as one does with a tracker, so
        the tracker keeps its lock (and its distance meter's offset); the ball then rests
        on the true surface.
        """
        if site is not None:
            docked = [module_id for module_id, m in self.modules.items() if m.docked]
            refusal = site_refusal(
                site,
                self.cell,
                reflector_on=self._reflector.on,
                docked=docked,
                tool=self.end_effector.tool,
                drilled=[h.hole_id for h in self.drilled_holes if h.hole_id is not None],
            )
            if refusal is not None:
                raise SimWorldError(refusal)
        self._smr = site
        if self._target == SMR:
            self._T_world_reflector = None  # no interpolation across the move
        what = f"ball placed on {site.label()}" if site else "ball taken away"
        self._event(self.t_s, "operator", what)

    def mount_reflector(self, body: str | None, *, break_beam: bool = True, index: int = 0) -> None:
        """The operator moves the reflector to ``body`` (c1, c2, chuck, a module, the frame),
        its adapter in Capto orientation ``index`` (`devices.sim.reflector.index_turn`).

        The beam breaks while it is carried, and the tracker re-acquires it. None takes it
        away.
        """
        chuck = self.end_effector.chuck
        docked = [module_id for module_id, module in self.modules.items() if module.docked]
        refusal = mount_refusal(body, self.cell, chuck.holds, chuck.closed, docked)
        if refusal is not None:
            raise SimWorldError(refusal)
        if body == "chuck":
            self.end_effector.hold_reflector(True)
        elif self._reflector.on == "chuck":
            self.end_effector.hold_reflector(False)
        if (
            self._smr is not None
            and self._smr.body == body
            and self._smr.feature
            in (
                "face",
                "flat0",
                "flat1",
                "flat2",
            )
        ):
            self._smr = None  # the adapter goes where the ball was: the ball comes off
        self._reflector.mount(body, self.end_effector.repeatability(), index)
        if self._target == REFLECTOR:
            self._T_world_reflector = None  # no interpolation across the move
            if break_beam:
                self.tracker.break_beam()
        where = f" at Capto index {index}" if index else ""
        self._event(
            self.t_s,
            "operator",
            f"reflector mounted on {body}{where}" if body else "reflector removed",
        )

    def mount_tool(self, tool: str | None) -> None:
        """The operator puts the drill or the spindle in the (closed, empty) chuck, or takes
        the tool out."""
        self.end_effector.mount_tool(self.t_s, tool)

    def add_occluder(self, occluder: OccluderSpec) -> None:
        """Something now stands in the cell (a person, a trolley) that can cut the beam."""
        self._line_of_sight.add(occluder)

    def remove_occluder(self, occluder_id: str) -> None:
        self._line_of_sight.remove(occluder_id)

    # -- truth, for the simulation-truth evaluator ------------------------------------------
    def body_poses(self) -> dict[str, Pose]:
        """The true pose in world of every body by name: ``robot/flange``, ``module/<id>``..."""
        flange = self.end_effector.T_world_flange
        poses = {
            "robot/base": self.truth.T_world_base,
            "robot/flange": Pose.from_matrix_unchecked(flange.copy()),
        }
        for mount in ROBOT_MOUNTS:
            poses[f"robot/{mount}"] = Pose.from_matrix_unchecked(
                self.end_effector.mount_matrix(mount)
            )
        for module_id, module in self.modules.items():
            poses[f"module/{module_id}"] = module.T_world_capto
        if self.frame is not None:
            poses[f"frame/{self.frame.id}/capto"] = self.frame.T_world_capto
            poses[f"frame/{self.frame.id}"] = self.frame.T_world_frame
        bushing = self.end_effector.bodies().get("bushing")
        if bushing is not None:
            poses["drill/bushing"] = Pose.from_matrix_unchecked(bushing)
        tcp = self.end_effector.bodies().get("tcp")
        if tcp is not None:
            poses["spindle/tcp"] = Pose.from_matrix_unchecked(tcp)
        reflector = self._reflector_matrix()
        if reflector is not None:
            poses["reflector"] = Pose.from_matrix_unchecked(reflector)
        smr = self._smr_centre()
        if smr is not None:
            poses["smr"] = Pose.from_translation(smr)
        return poses

    def _event(self, t: float, source: str, message: str) -> None:
        self.events.append(SimEvent(t, source, message))
