"""The cell description: which devices and bodies make up a cell, and where they stand.

One TOML file describes a cell. The top-level sections are what the plant knows
(device ids, nominal CAD relations). The ``[sim]`` section says how the simulated
world truly is; only the simulation launcher reads it, never the controller.
The default cell that the shipped tasks use is ``cell/data/default_cell.toml``.
"""

from __future__ import annotations

import json
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cell.pose_model import PoseModel
from cell.protocol.keys import DeviceId

SCHEMA = "cell-description/1"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TrackerSpec(_Strict):
    id: str = "t1"
    model: Literal["LTD800", "ION", "C-track"] = Field(
        "LTD800", description="LTD800 or ION (laser trackers), or C-track (the optical CMM)"
    )
    reflector_adapter: PoseModel | None = Field(
        None,
        description="nominal T_capto_reflector: the reflector's Capto adapter, the same on "
        "c1, c2, the chuck, a module's or the drill frame's Capto",
    )


DOCKED_JOINT_EXCURSION_RAD = (
    math.radians(10.0),
    math.radians(10.0),
    math.radians(10.0),
    math.radians(20.0),
    math.radians(20.0),
    math.radians(20.0),
)
"""How far each axis may turn from where it docked while the robot holds a module.

About twice what the default cell needs to carry a hexapod to every corner of its travel
at once (4.2° on axes 1-3, 13° on axes 4-6, measured with the nominal IRB4400 at the
default cell's poses; docs/controller.md), and far from the turns of a wrong unit."""


class DHLinkSpec(_Strict):
    """One standard-DH link (cell.kinematics.DHLink): m and rad, limits of the axis angle."""

    alpha_rad: float
    a_m: float
    d_m: float
    offset_rad: float = 0.0
    q_min_rad: float
    q_max_rad: float


class RobotKinematics(_Strict):
    """The robot's kinematic model when it is not a shipped one: a DH table or a URDF."""

    dh: list[DHLinkSpec] | None = Field(None, description="six standard-DH links")
    urdf: str | None = Field(
        None, description="a URDF file, relative to the cell description (needs cell[urdf])"
    )
    base_link: str | None = Field(None, description="the URDF's base link (default: its root)")
    tip_link: str | None = Field(
        None, description="the URDF's flange link, z out of the flange (default: flange, tool0)"
    )
    coupling: list[list[float]] | None = Field(
        None, description="6×6 C in θ = C·q + offset (default: identity; the IRB4400's q3 − q2)"
    )
    q_limits_rad: list[tuple[float, float]] | None = Field(
        None, description="axis limits (min, max) for a URDF whose joints are coupled"
    )

    @model_validator(mode="after")
    def _one_source(self) -> RobotKinematics:
        if (self.dh is None) == (self.urdf is None):
            raise ValueError("robot.kinematics needs exactly one of dh (a table) or urdf (a file)")
        if self.dh is not None and len(self.dh) != 6:
            raise ValueError(f"robot.kinematics.dh needs 6 links, got {len(self.dh)}")
        if self.coupling is not None and (
            len(self.coupling) != 6 or any(len(row) != 6 for row in self.coupling)
        ):
            raise ValueError("robot.kinematics.coupling must be 6 rows of 6 numbers")
        return self


class RobotSpec(_Strict):
    id: str = "r1"
    model: str = Field(
        "IRB4400",
        description="a shipped model (IRB4400, KR120R2500PRO), or a name for [robot.kinematics]",
    )
    kinematics: RobotKinematics | None = Field(
        None, description="the kinematic model, when it is not a shipped one"
    )
    base: PoseModel | None = Field(
        None, description="nominal T_world_base from the cell layout; calibration measures it"
    )
    mounts: dict[str, PoseModel] = Field(
        default_factory=dict, description="nominal T_flange_<mount> for c1, c2 and the chuck"
    )
    chuck_capto: PoseModel | None = Field(
        None, description="nominal T_chuck_capto of a male Capto clamped in the chuck"
    )
    docked_joint_excursion_rad: tuple[float, float, float, float, float, float] = Field(
        DOCKED_JOINT_EXCURSION_RAD,
        description="while docked, each axis stays this close to its angle at the docking",
    )

    @field_validator("docked_joint_excursion_rad")
    @classmethod
    def _positive_excursion(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if min(value) <= 0.0:
            raise ValueError(f"every axis needs a positive excursion, got {value}")
        return value

    @model_validator(mode="after")
    def _known_model(self) -> RobotSpec:
        from cell.robots.catalog import MODELS

        if self.kinematics is None and self.model not in MODELS:
            raise ValueError(
                f"robot.model {self.model!r} is not a shipped model ({', '.join(MODELS)}); "
                "give its [robot.kinematics] (a DH table or a URDF)"
            )
        return self


class PlcSpec(_Strict):
    id: str = "p1"
    cycle_ms: float = Field(1.0, gt=0.0, description="EtherCAT cycle, milliseconds")


class Travel(_Strict):
    """A module's range about its installed pose: ± per axis of its capto frame.

    Translations along x, y, z and the rotation vector's components about them.
    """

    position_m: tuple[float, float, float]
    rotation_rad: tuple[float, float, float]

    @model_validator(mode="after")
    def _positive(self) -> Travel:
        if min(self.position_m) <= 0.0 or min(self.rotation_rad) <= 0.0:
            raise ValueError(f"travel must be positive on every axis, got {self}")
        return self


TRAVEL = {
    # Assumptions (the thesis gives no ranges; fig. 8.1 moves a hexapod about 1.5 mm and
    # 1°): a fixture hexapod's ±25 mm and ±5°, a pogo stick's long stroke along its axis.
    "hexapod": Travel(position_m=(0.025, 0.025, 0.025), rotation_rad=(math.radians(5.0),) * 3),
    "pogo": Travel(position_m=(0.01, 0.01, 0.05), rotation_rad=(math.radians(5.0),) * 3),
}
"""The default travel of each module kind; a module's ``travel`` replaces it."""


class ModuleSpec(_Strict):
    id: str
    kind: Literal["hexapod", "pogo"]
    capto: PoseModel | None = Field(
        None, description="nominal T_world_capto where the module is installed (CAD)"
    )
    travel: Travel | None = Field(
        None, description="range about the installed capto; default by kind (TRAVEL)"
    )

    @property
    def travel_range(self) -> Travel:
        """The module's travel: its own, else its kind's default."""
        return self.travel if self.travel is not None else TRAVEL[self.kind]


class HoleSpec(_Strict):
    id: str
    position_m: tuple[float, float] = Field(
        description="x, y in the drill frame, on the plate's top surface"
    )
    diameter_m: float = Field(6e-3, gt=0.0)
    depth_m: float = Field(3e-3, gt=0.0)


class DrillFrameSpec(_Strict):
    id: str = "frame-1"
    capto: PoseModel | None = Field(None, description="nominal T_world_capto of the frame")
    frame: PoseModel | None = Field(
        None, description="nominal T_capto_frame: the plate's frame (z into the plate)"
    )
    plate_thickness_m: float = Field(3e-3, gt=0.0)
    plate_size_m: tuple[float, float] = Field(
        (0.20, 0.12), description="the plate's extent along frame x and y from its corner"
    )
    holes: list[HoleSpec] = Field(default_factory=list)

    @field_validator("holes")
    @classmethod
    def _unique_holes(cls, holes: list[HoleSpec]) -> list[HoleSpec]:
        ids = [h.id for h in holes]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise ValueError(f"hole ids must be unique, repeated: {', '.join(duplicates)}")
        return holes


class DrillSpec(_Strict):
    id: str = "drill-1"
    bushing: PoseModel | None = Field(
        None, description="nominal T_capto_bushing: the bushing tip from the drill's Capto"
    )
    mass_kg: float = Field(6.0, ge=0.0)
    com_m: tuple[float, float, float] = Field(
        (0.0, 0.0, -0.12), description="centre of mass in the drill's Capto frame"
    )


class SpindleSpec(_Strict):
    """A milling spindle, a Capto tool like the drill (seed 002: the machining robot's tool)."""

    id: str = "spindle-1"
    tcp: PoseModel | None = Field(
        None,
        description="nominal T_capto_tcp: the cutter's tip on the spindle's Capto, z along "
        "the tool axis out of the spindle",
    )
    mass_kg: float = Field(12.0, ge=0.0)
    com_m: tuple[float, float, float] = Field(
        (0.0, 0.0, -0.10), description="centre of mass in the spindle's Capto frame"
    )


class Spread(_Strict):
    """1σ per axis of a true relation's difference from its nominal one."""

    position_m: float = Field(ge=0.0)
    rotation_rad: float = Field(ge=0.0)


class SimErrors(_Strict):
    """How far the true cell lies from the nominal one, 1σ per axis (seeded draws)."""

    base: Spread = Spread(position_m=5e-3, rotation_rad=3.5e-3)  # floor layout, ±0.2°
    mounts: Spread = Spread(position_m=0.3e-3, rotation_rad=1.7e-3)  # c1/c2 adapters
    chuck: Spread = Spread(position_m=0.1e-3, rotation_rad=0.9e-3)
    chuck_capto: Spread = Spread(position_m=20e-6, rotation_rad=0.17e-3)
    reflector_adapter: Spread = Spread(position_m=0.1e-3, rotation_rad=0.9e-3)
    modules: Spread = Spread(position_m=1e-3, rotation_rad=3.5e-3)  # set by hand
    frame_capto: Spread = Spread(position_m=1e-3, rotation_rad=3.5e-3)
    frame: Spread = Spread(position_m=0.2e-3, rotation_rad=0.9e-3)  # plate in its frame
    bushing: Spread = Spread(position_m=0.3e-3, rotation_rad=1.7e-3)  # sleeve screwed by hand
    tcp: Spread = Spread(position_m=0.05e-3, rotation_rad=0.2e-3)  # cutter set in its holder
    capto_repeatability: Spread = Spread(position_m=2e-6, rotation_rad=10e-6)  # per clamping
    tracker_bias: float = Field(
        1.0,
        ge=0.0,
        description="scale of the tracker's session bias (direction field, distance-meter "
        "offset, orientation bias): 1 the specification, 0 none (an experiment)",
    )
    tracker_noise: float = Field(
        1.0, ge=0.0, description="scale of the tracker's vibration, white and dynamic noise"
    )
    module_spring_back: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="share of a module's wind-up released when the chuck opens: 1 as "
        "modelled, 0 none (an experiment)",
    )


class SimTruth(_Strict):
    """True relations given explicitly; each replaces the seeded draw around its nominal."""

    base: PoseModel | None = None
    mounts: dict[str, PoseModel] = Field(default_factory=dict)
    chuck_capto: PoseModel | None = None
    reflector_adapter: PoseModel | None = None
    modules: dict[str, PoseModel] = Field(default_factory=dict)
    frame_capto: PoseModel | None = None
    frame: PoseModel | None = None
    bushing: PoseModel | None = None
    tcp: PoseModel | None = None


class OccluderSpec(_Strict):
    """Something in the cell that can cut the tracker's beam: a sphere or a world box."""

    id: str
    center_m: tuple[float, float, float]
    radius_m: float | None = Field(None, gt=0.0, description="a sphere")
    half_extents_m: tuple[float, float, float] | None = Field(
        None, description="an axis-aligned box in world"
    )

    @model_validator(mode="after")
    def _one_shape(self) -> OccluderSpec:
        if (self.radius_m is None) == (self.half_extents_m is None):
            raise ValueError(
                f"occluder {self.id!r} needs exactly one of radius_m (sphere) or "
                "half_extents_m (box)"
            )
        if self.half_extents_m is not None and min(self.half_extents_m) <= 0.0:
            raise ValueError(f"occluder {self.id!r}: half_extents_m must all be positive")
        return self


class SimSection(_Strict):
    """How the simulated cell truly is. Only the simulation reads it, never the controller."""

    seed: int = Field(0, ge=0, description="one seed for every random draw of the simulation")
    errors: SimErrors = SimErrors()
    truth: SimTruth = SimTruth()
    reflector_on: str | None = Field(
        "c2",
        description="where the reflector is mounted at the start: c1, c2, chuck, a "
        "module id or the drill frame id; none if absent",
    )
    tool: Literal["drill", "spindle"] | None = Field(
        None, description="the tool in the chuck at the start"
    )
    occluders: list[OccluderSpec] = Field(default_factory=list)
    robot: dict[str, Any] = Field(
        default_factory=dict,
        description="overrides of the simulated robot's error parameters (RobotErrorParams)",
    )
    machining: dict[str, Any] = Field(
        default_factory=dict,
        description="the part on the fixture and the cutting model: [sim.machining.part] "
        "and [sim.machining.cutting] (devices.sim.machining)",
    )


class CellDescription(_Strict):
    schema_: str = Field(SCHEMA, alias="schema")
    id: str = Field("lab", description="cell id: the bus keys are rooted at cell/<id>/")
    tracker: TrackerSpec = TrackerSpec()
    robot: RobotSpec = RobotSpec()
    plc: PlcSpec = PlcSpec()
    modules: list[ModuleSpec] = Field(default_factory=list)
    drill_frame: DrillFrameSpec | None = None
    drill: DrillSpec | None = None
    spindle: SpindleSpec | None = None
    sim: SimSection = SimSection()

    @model_validator(mode="after")
    def _consistent(self) -> CellDescription:
        ids = [m.id for m in self.modules]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise ValueError(f"module ids must be unique, repeated: {', '.join(duplicates)}")
        unknown = sorted(set(self.sim.truth.modules) - set(ids))
        if unknown:
            raise ValueError(
                f"sim.truth.modules names {', '.join(unknown)}, which are not in [[modules]] "
                f"(modules: {', '.join(ids) or 'none'})"
            )
        bodies = self.reflector_mounts
        if self.sim.reflector_on is not None and self.sim.reflector_on not in bodies:
            raise ValueError(
                f"sim.reflector_on = {self.sim.reflector_on!r} is not a place for the "
                f"reflector; use one of: {', '.join(bodies)}"
            )
        if self.sim.tool == "drill" and self.drill is None:
            raise ValueError("sim.tool = 'drill' needs a [drill] section")
        if self.sim.tool == "spindle" and self.spindle is None:
            raise ValueError("sim.tool = 'spindle' needs a [spindle] section")
        return self

    @property
    def reflector_mounts(self) -> list[str]:
        """Where the reflector can be mounted: the robot's mounts, modules, the drill frame."""
        frame = [self.drill_frame.id] if self.drill_frame is not None else []
        return ["c1", "c2", "chuck", *(m.id for m in self.modules), *frame]

    def module(self, module_id: str) -> ModuleSpec:
        for module in self.modules:
            if module.id == module_id:
                return module
        known = ", ".join(m.id for m in self.modules) or "none"
        raise KeyError(f"no module {module_id!r} in cell {self.id!r} (modules: {known})")


class CellDescriptionError(ValueError):
    """A cell description file that cannot be used; the message names the file."""


def cell_devices(cell: CellDescription) -> list[DeviceId]:
    """Every device of the cell description, in the order a launcher starts their agents."""
    return [
        DeviceId("plc", cell.plc.id),
        DeviceId("robot", cell.robot.id),
        DeviceId("tracker", cell.tracker.id),
        *(DeviceId("module", m.id) for m in cell.modules),
    ]


def default_cell_path() -> Path:
    return Path(str(resources.files("cell.data").joinpath("default_cell.toml")))


def load_cell(path: str | Path | None = None) -> CellDescription:
    """Load a cell description, or the default cell when ``path`` is None.

    TOML, or the JSON of a `CellDescription` that a launcher writes for its processes.
    """
    file = Path(path) if path is not None else default_cell_path()
    if file.suffix == ".json":
        try:
            return CellDescription.model_validate(json.loads(file.read_text(encoding="utf-8")))
        except (OSError, ValueError) as exc:
            raise CellDescriptionError(f"{file}: not a cell description: {exc}") from exc
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise CellDescriptionError(f"{file}: no such cell description file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise CellDescriptionError(f"{file}: not valid TOML: {exc}") from exc
    try:
        cell = CellDescription.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()
        )
        raise CellDescriptionError(f"{file}: {problems}") from exc
    kinematics = cell.robot.kinematics
    if kinematics is not None and kinematics.urdf is not None:
        urdf = Path(kinematics.urdf)
        if not urdf.is_absolute():
            urdf = (file.parent / urdf).resolve()
            robot = cell.robot.model_copy(
                update={"kinematics": kinematics.model_copy(update={"urdf": str(urdf)})}
            )
            cell = cell.model_copy(update={"robot": robot})
    return cell
