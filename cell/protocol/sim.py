"""The simulation's truth (``sim/body``, ``sim/state``) and its commands (``sim/cmd``).

Simulation only: the controller's control path never reads these (docs/simulation.md).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, Field

from cell.pose_model import PoseModel
from cell.protocol.messages import Message, Name, StreamMessage, bounded_vector

Force3 = bounded_vector(1e6, "N")
Torque3 = bounded_vector(1e6, "N·m")
Point3 = bounded_vector(1e4, "m")

__all__ = [
    "BodyPose",
    "DrilledHole",
    "ModuleContact",
    "MountReflector",
    "MountTool",
    "PlaceSmr",
    "SimBeamBreak",
    "SimModuleTruth",
    "SimPlcTruth",
    "SimReset",
    "SimRobotTruth",
    "SimTrackerTruth",
    "SimTruth",
]


class BodyPose(StreamMessage):
    """Simulation truth: the true pose of a body in world (``cell/<cell>/sim/body/<body>``)."""

    body: Name = Field(description="flange, c2, chuck.capto, hexapod-1.capto, bushing, ...")
    T_world_body: PoseModel
    seed: int | None = Field(None, ge=0, description="seed of the simulated cell")


class SimTruth(StreamMessage):
    """Base of a sim agent's own truth on ``sim/state/<kind>/<id>``.

    ``seed`` is the seed of the simulated cell it belongs to: after a ``reset`` to a new
    seed, agents ignore truth that still carries the old one.
    """

    seed: int = Field(ge=0)


class DrilledHole(Message):
    """Simulation truth: where a hole was truly drilled, in the drill frame's coordinates.

    Positions are (x, y) on the plate's top surface, m: the tip at feed start (entry) and
    at the end of the feed (exit). ``hole_id`` is the nearest planned hole (None if none
    lies within its own diameter); the errors are in-plane distances from it.
    """

    hole_id: str | None
    planned_xy_m: tuple[float, float] | None
    entry_xy_m: tuple[float, float]
    exit_xy_m: tuple[float, float]
    pre_pressure: bool
    t_start_s: float
    t_end_s: float
    through: bool = Field(True, description="False when the feed stopped short of the depth")
    frame: str = Field("", description="the drill frame's id")

    @property
    def entry_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.entry_xy_m, self.planned_xy_m)

    @property
    def exit_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.exit_xy_m, self.planned_xy_m)

    @property
    def position_error_m(self) -> float | None:
        """Error of the hole's centre: the mean of entry and exit against the plan."""
        if self.planned_xy_m is None:
            return None
        centre = (
            (self.entry_xy_m[0] + self.exit_xy_m[0]) / 2,
            (self.entry_xy_m[1] + self.exit_xy_m[1]) / 2,
        )
        return math.dist(centre, self.planned_xy_m)


class SimRobotTruth(SimTruth):
    """The robot agent's truth: its chuck, the sensors it drives, the holes it drilled.

    ``sensors`` are wires to the PLC's inputs (chuck_clamped, pre_pressure,
    depth_reached), which the PLC agent copies into its process image.
    """

    chuck_closed: bool
    chuck_holds: Name | None = Field(description="a module id, drill, reflector, or None")
    tool: Name | None = Field(None, description="the tool mounted in the chuck: drill or None")
    sensors: dict[Name, bool] = Field(default_factory=dict, max_length=256)
    holes: tuple[DrilledHole, ...] = Field((), max_length=10_000)


def _bounded6(low: float, high: float, unit: str) -> object:
    """Six components (three linear, three angular) within [``low``, ``high``] (``unit``):
    out-of-range values are refused on decode rather than fed into the robot's model."""

    def check(value: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(v) and low <= v <= high for v in value):
            raise ValueError(f"components must lie within [{low:g}, {high:g}] {unit}, got {value}")
        return value

    return Annotated[tuple[float, float, float, float, float, float], AfterValidator(check)]


Gains6 = _bounded6(0.0, 1e10, "N/m, N·m/rad or N·s/m, N·m·s/rad")
Wrench6 = _bounded6(-1e6, 1e6, "N, N·m")
Flags6 = tuple[bool, bool, bool, bool, bool, bool]


class ModuleContact(Message):
    """A docked module's contact law as it stands (`devices.sim.modules.ContactLaw`): per
    axis of its base frame (``axes``), a spring about ``rest`` where it sticks, the Coulomb
    force where it slides, viscous friction. The robot agent evaluates it at the chuck's
    pose in each of its ticks and solves it with its own compliance."""

    rest: PoseModel = Field(description="where the capto would be with no wind-up, world")
    axes: PoseModel = Field(description="the module's base axes in world (rotation only)")
    stiffness: Gains6 = Field(description="N/m ×3, N·m/rad ×3")  # type: ignore[valid-type]
    sticking: Flags6
    sliding_wrench: Wrench6 = Field(  # type: ignore[valid-type]
        description="N ×3, N·m ×3, on the chuck, module axes"
    )
    viscous: Gains6 = Field(description="N·s/m ×3, N·m·s/rad ×3")  # type: ignore[valid-type]
    at_end_stop: bool = False


class SimModuleTruth(SimTruth):
    """A module agent's truth: brake, docking, the wrench it puts on the chuck.

    ``force_N`` and ``torque_Nm`` act on the chuck at the module's capto origin
    ``at_m``, in world axes, as the module felt them at the chuck's last pose; ``contact``
    is the law the robot agent couples with its compliance (protocol 1.4).
    """

    module: Name
    docked: bool
    locked: bool
    sensors: dict[Name, bool] = Field(default_factory=dict, max_length=256)
    force_N: Force3 = (0.0, 0.0, 0.0)  # type: ignore[valid-type]
    torque_Nm: Torque3 = (0.0, 0.0, 0.0)  # type: ignore[valid-type]
    at_m: Point3 = (0.0, 0.0, 0.0)  # type: ignore[valid-type]
    wind_up_m: float = Field(0.0, ge=0.0, le=1.0, description="elastic deflection of the joints, m")
    contact: ModuleContact | None = Field(None, description="while docked: the contact law")


class SimTrackerTruth(SimTruth):
    """The tracker agent's truth: which body each reflector sits on, and the target it tracks."""

    reflectors: dict[Name, Name | None] = Field(default_factory=dict, max_length=256)
    selected: Name
    smr: Name | None = Field(None, description="where the ball prism rests (1.4)")


class SimPlcTruth(SimTruth):
    """The PLC agent's truth: what its I/O terminal drives on each output wire, and the
    robot bridge's enable bit (the hard-wired stop of thesis 7.1.2: off stops the robot)."""

    applied: dict[Name, bool] = Field(default_factory=dict, max_length=1024)
    robot_enabled: bool = True


class MountReflector(Message):
    """Sim command ``mount_reflector``: the operator moves a reflector or SMR onto a body.

    In a real cell a task's operator message asks for this; in simulation the
    sim world carries it out, so that the tracker then sees the reflector there.
    """

    target: Name = Field(description="reflector or SMR name, as TrackerSample.target")
    body: Name | None = Field(
        description="where it goes: c1, c2, chuck, a module id, the drill frame id; None "
        "takes it away"
    )
    index: int = Field(
        0, ge=0, le=2, description="the Capto's indexed orientation of the adapter (1.4)"
    )


class PlaceSmr(Message):
    """Sim command ``place_smr`` (1.4): the operator puts the 1.5-inch ball prism on a site.

    ``feature`` of ``body`` at (``u``, ``v``) in the body's own frame (m; an angle in rad
    for a sleeve), ``hole`` a drilled hole's id for the feature ``hole``; the sites are
    those of `devices.sim.smr`. The simulation puts the ball on the true surface; ``body``
    None takes it away.
    """

    body: Name | None = Field(description="a module, the drill frame, bushing, c1 or c2")
    feature: Name = Field("", description="face, flat0-2, top, front, upper, hole, tip, sleeve")
    u: float = Field(0.0, ge=-100.0, le=100.0)
    v: float = Field(0.0, ge=-100.0, le=100.0)
    hole: Name | None = None


class MountTool(Message):
    """Sim command ``mount_tool``: the operator puts the drill or the spindle (1.5) in the
    chuck, or takes the tool out."""

    tool: Literal["drill", "spindle"] | None


class SimBeamBreak(Message):
    """Sim command ``break_beam``: someone walks through the beam for ``duration_s``."""

    duration_s: float = Field(0.0, ge=0.0, le=3600.0)


class SimReset(Message):
    """Sim command ``reset``: every sim agent rebuilds its model from the cell and ``seed``.

    Served by every simulated agent on the same key: a querier sends it to all of them
    (zenoh QueryTarget.ALL) and collects one `Ack` from each, whose ``detail`` names the
    device. Processes and sessions stay up, so a benchmark can run many seeded cells.
    """

    seed: int = Field(ge=0)
