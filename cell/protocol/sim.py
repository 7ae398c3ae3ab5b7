"""The simulation's truth (``sim/body``, ``sim/state``) and its commands (``sim/cmd``).

Simulation only: the controller's control path never reads these (docs/simulation.md).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field

from cell.pose_model import PoseModel, Vector3
from cell.protocol.messages import Message, StreamMessage

__all__ = [
    "BodyPose",
    "DrilledHole",
    "MountReflector",
    "MountTool",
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

    body: str = Field(description="flange, c2, chuck.capto, hexapod-1.capto, bushing, ...")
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
    chuck_holds: str | None = Field(description="a module id, drill, reflector, or None")
    tool: str | None = Field(None, description="the tool mounted in the chuck: drill or None")
    sensors: dict[str, bool] = Field(default_factory=dict)
    holes: tuple[DrilledHole, ...] = ()


class SimModuleTruth(SimTruth):
    """A module agent's truth: brake, docking, the wrench it puts on the chuck.

    ``force_N`` and ``torque_Nm`` act on the chuck at the module's capto origin
    ``at_m``, in world axes; the robot agent applies them to its compliance.
    """

    module: str
    docked: bool
    locked: bool
    sensors: dict[str, bool] = Field(default_factory=dict)
    force_N: Vector3 = (0.0, 0.0, 0.0)
    torque_Nm: Vector3 = (0.0, 0.0, 0.0)
    at_m: Vector3 = (0.0, 0.0, 0.0)
    wind_up_m: float = Field(0.0, ge=0.0, description="elastic deflection of the joints, m")


class SimTrackerTruth(SimTruth):
    """The tracker agent's truth: which body each reflector sits on, and the target it tracks."""

    reflectors: dict[str, str | None] = Field(default_factory=dict)
    selected: str


class SimPlcTruth(SimTruth):
    """The PLC agent's truth: what its I/O terminal drives on each output wire, and the
    robot bridge's enable bit (the hard-wired stop of thesis 7.1.2: off stops the robot)."""

    applied: dict[str, bool] = Field(default_factory=dict)
    robot_enabled: bool = True


class MountReflector(Message):
    """Sim command ``mount_reflector``: the operator moves a reflector or SMR onto a body.

    In a real cell a task's operator message asks for this; in simulation the
    sim world carries it out, so that the tracker then sees the reflector there.
    """

    target: str = Field(description="reflector or SMR name, as TrackerSample.target")
    body: str | None = Field(
        description="where it goes: c1, c2, chuck, a module id, the drill frame id; None "
        "takes it away"
    )


class MountTool(Message):
    """Sim command ``mount_tool``: the operator puts the drill or the spindle (1.4) in the
    chuck, or takes the tool out."""

    tool: Literal["drill", "spindle"] | None


class SimBeamBreak(Message):
    """Sim command ``break_beam``: someone walks through the beam for ``duration_s``."""

    duration_s: float = Field(0.0, ge=0.0)


class SimReset(Message):
    """Sim command ``reset``: every sim agent rebuilds its model from the cell and ``seed``.

    Served by every simulated agent on the same key: a querier sends it to all of them
    (zenoh QueryTarget.ALL) and collects one `Ack` from each, whose ``detail`` names the
    device. Processes and sessions stay up, so a benchmark can run many seeded cells.
    """

    seed: int = Field(ge=0)
