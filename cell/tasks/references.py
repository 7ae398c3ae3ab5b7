"""What CAD knows about the cell: reference locations, drill frames with holes, tool offsets."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.tasks.fields import FrameId, Length, ModuleId, Repeated

OffsetFrame = Literal["flange", "c1", "c2", "chuck", "bushing", "tcp", "capto", "reflector"]

KNOWN_OFFSETS = {
    "T_flange_c1": "the male capto c1 beside the chuck (thesis 2.2)",
    "T_flange_c2": "the male capto c2 beside the chuck (thesis 2.2)",
    "T_flange_chuck": "the chuck on the flange (thesis 2.2)",
    "T_chuck_capto": "a male capto clamped in the chuck (thesis 6.4: ext)",
    "T_capto_bushing": "the drill's bushing tip on the drill's capto (thesis 6.2)",
    "T_capto_tcp": "the milling cutter's tip on the spindle's capto",
    "T_capto_reflector": "the reflector's adapter on a capto (thesis 2.1.2, 8.4)",
}
"""The tool offsets a task file may state; calibrations in the store take precedence."""


class _Reference(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    sourceline: int = Field(0, ge=0)


class Location(_Reference):
    """A reference pose in world (tracker) coordinates: B of the compensation law.

    For a module it is where its capto must be; ``module`` names the module so
    that an adjust can be checked against the module it moves.
    """

    id: str
    module: ModuleId | None = None
    pose: PoseModel


class Hole(_Reference):
    """A hole in drill-frame coordinates; z points into the plate, along the drilling."""

    id: str
    pose: PoseModel = Field(description="T_frame_hole")
    diameter_m: Length = Field(gt=0.0)
    depth_m: Length = Field(gt=0.0)


class DrillFrame(_Reference):
    """A drill frame (thesis fig. 2.8) as CAD places it, with its holes.

    ``pose`` is T_world_frame from CAD. ``capto`` is T_frame_capto, the frame's
    capto interface, so that a probe of the capto relocates the frame if it was
    moved (thesis 6.3, eq. 6.14).
    """

    id: FrameId
    pose: PoseModel
    capto: PoseModel | None = None
    holes: Annotated[tuple[Hole, ...], Repeated("hole")] = ()

    def hole(self, hole_id: str) -> Hole | None:
        return next((h for h in self.holes if h.id == hole_id), None)

    def T_world_hole(self, hole: Hole, T_world_frame: Pose | None = None) -> Pose:
        """The bushing target for ``hole``: the frame as CAD placed it, or as measured."""
        frame = T_world_frame if T_world_frame is not None else self.pose.to_pose()
        return frame @ hole.pose.to_pose()


class Offset(_Reference):
    """A nominal tool offset T_<from>_<to>, e.g. T_flange_c2 or T_capto_bushing."""

    from_: OffsetFrame
    to: OffsetFrame
    pose: PoseModel

    @property
    def name(self) -> str:
        return f"T_{self.from_}_{self.to}"


class References(BaseModel):
    """The ``<references>`` section of a task file, in SI."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    locations: Annotated[tuple[Location, ...], Repeated("location")] = ()
    drill_frames: Annotated[tuple[DrillFrame, ...], Repeated("drill-frame")] = ()
    offsets: Annotated[tuple[Offset, ...], Repeated("offset")] = ()

    def location(self, name: str) -> Location | None:
        return next((x for x in self.locations if x.id == name), None)

    def drill_frame(self, frame_id: str) -> DrillFrame | None:
        return next((x for x in self.drill_frames if x.id == frame_id), None)

    def offset(self, name: str) -> Offset | None:
        return next((x for x in self.offsets if x.name == name), None)
