"""The cell as the dashboard draws it before anything is measured: the description's nominal layout.

Everything here is the plant's nominal CAD relation from the cell description
(`cell.celldesc`), never its ``[sim]`` truth. Events replace the nominal values
as the run goes: the controller's T_world_base, a probed capto, a measured hole.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cell.celldesc import CellDescription, RobotSpec
from cell.geometry import Pose

__all__ = ["CellLayout", "HoleLayout", "ModuleLayout"]

MODULE_SIZES_M = {"hexapod": (0.36, 0.36, 0.25), "pogo": (0.10, 0.10, 0.45)}
"""Bounding box of a module's body below its capto (x, y, z), m: for drawing only."""


@dataclass(frozen=True)
class ModuleLayout:
    id: str
    kind: str
    T_world_capto: Pose | None
    """Nominal capto pose in world (CAD), None when the description has none."""

    @property
    def size_m(self) -> tuple[float, float, float]:
        return MODULE_SIZES_M.get(self.kind, (0.2, 0.2, 0.2))


@dataclass(frozen=True)
class HoleLayout:
    id: str
    x_m: float
    y_m: float
    diameter_m: float


@dataclass(frozen=True)
class CellLayout:
    """What the description says of where things stand, in world (the tracker frame)."""

    cell_id: str
    tracker: str
    tracker_model: str
    robot: str
    T_world_base: Pose | None
    mounts: dict[str, Pose] = field(default_factory=dict)
    """T_flange_<mount> for c1, c2 and the chuck."""
    T_chuck_capto: Pose | None = None
    T_capto_reflector: Pose | None = None
    modules: tuple[ModuleLayout, ...] = ()
    drill_frame: str | None = None
    T_world_frame_capto: Pose | None = None
    """Nominal capto pose of the drill frame in world."""
    T_capto_frame: Pose | None = None
    """Nominal plate frame in the drill frame's capto."""
    plate_size_m: tuple[float, float] = (0.20, 0.12)
    plate_thickness_m: float = 3e-3
    holes: tuple[HoleLayout, ...] = ()
    robot_spec: RobotSpec = field(default_factory=RobotSpec)
    """The robot's model as the description gives it (`cell.robots.robot_model`)."""

    @classmethod
    def from_description(cls, cell: CellDescription) -> CellLayout:
        robot = cell.robot
        modules = tuple(
            ModuleLayout(m.id, m.kind, m.capto.to_pose() if m.capto is not None else None)
            for m in cell.modules
        )
        frame = cell.drill_frame
        holes: tuple[HoleLayout, ...] = ()
        plate: dict[str, Any] = {}
        if frame is not None:
            plate = {
                "T_world_frame_capto": frame.capto.to_pose() if frame.capto else None,
                "T_capto_frame": frame.frame.to_pose() if frame.frame else None,
                "plate_size_m": frame.plate_size_m,
                "plate_thickness_m": frame.plate_thickness_m,
            }
            holes = tuple(
                HoleLayout(h.id, h.position_m[0], h.position_m[1], h.diameter_m)
                for h in frame.holes
            )
        adapter = cell.tracker.reflector_adapter
        return cls(
            cell_id=cell.id,
            tracker=cell.tracker.id,
            tracker_model=cell.tracker.model,
            robot=robot.id,
            T_world_base=robot.base.to_pose() if robot.base is not None else None,
            mounts={name: pose.to_pose() for name, pose in robot.mounts.items()},
            T_chuck_capto=robot.chuck_capto.to_pose() if robot.chuck_capto is not None else None,
            T_capto_reflector=adapter.to_pose() if adapter is not None else None,
            modules=modules,
            drill_frame=frame.id if frame is not None else None,
            holes=holes,
            robot_spec=robot,
            **plate,
        )

    def frame_from_capto(self, T_world_capto: Pose | None) -> Pose | None:
        """T_world_frame of the drill frame's plate, given its capto in world."""
        if T_world_capto is None or self.T_capto_frame is None:
            return None
        return T_world_capto @ self.T_capto_frame

    def module(self, module_id: str) -> ModuleLayout | None:
        return next((m for m in self.modules if m.id == module_id), None)

    def hole(self, hole_id: str) -> HoleLayout | None:
        return next((h for h in self.holes if h.id == hole_id), None)
