"""The polyline task: a control point through a list of poses at a feed (``polyline``).

An NC program from CAM is a list of points with the feed between them, run as successive
linear moves (G1, RAPID MoveL with zones) that the controller blends without stopping at
the points (seed 002, 3.3.1). This is that program as a task: the point is moved to the
first pose, stands there ``pause`` seconds (the seed's synchronisation pause), then runs
through every pose at ``speed``; the tracker's (or the optical CMM's) samples of the whole
pause and path are journaled, so that `cell correct` can correct the program off-line.

It runs without the real-time loop: the `path` task (`cell.tasks.path`) is the one whose path
is corrected every 4 ms while it runs; a polyline is corrected off-line, between its runs,
and runs on the same ``move_path`` (its waypoints a blended `cell.path.ToolPath` polyline).
Arming the loop along a polyline is not done. A corrected program keeps the points it was
corrected for as ``<target>`` elements, one per ``<waypoint>``: the error of its run is
measured against them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

from pydantic import BaseModel, ConfigDict, Field

from cell.pose_model import PoseModel
from cell.tasks.fields import Duration, Repeated, Speed
from cell.tasks.model import ControlPoint, TaskModel

if TYPE_CHECKING:
    from cell.tasks.checks import SequenceState

__all__ = ["PATH_ZONE_M", "PathPoint", "PolylineTask"]

SEED_FEED_MPS = 1.72 / 60.0
"""Seed 002, table 1: Vf = 1720 mm/min."""
PATH_ZONE_M = 0.5e-3
"""Each waypoint's blend, as a RAPID zone or KRL's $APO: a fillet that leaves the lines this
far before the point (`cell.path.ToolPath.polyline`), so that the controller runs the
program without stopping at its points. At the contour's 11 mm spacing and 0.3° turns the
fillet passes within 1 µm of each point."""


class PathPoint(BaseModel):
    """One pose of a path: where the control point is to be, in world."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    pose: PoseModel
    sourceline: int = Field(0, ge=0)


class PolylineTask(TaskModel):
    """Run the control point through its poses at a feed, measured (seed 002, 3.3.1).

    ``cut_from`` and ``cut_to`` number (from 1) the first and last point in the material:
    the part of the path the off-line correction corrects (seed 4). ``spindle`` runs the
    spindle through the PLC from before the pause to the end of the path.
    """

    ELEMENT = "polyline"

    point: ControlPoint = "tcp"
    speed_mps: Speed = Field(gt=0.0, description="the feed along the path")
    approach_speed_mps: Speed = Field(0.05, gt=0.0, description="to the first point")
    pause_s: Duration = Field(2.0, ge=0.0, description="seed 3.3.1: at the first point")
    spindle: bool = False
    cut_from: int | None = Field(None, ge=1, description="first point in the material")
    cut_to: int | None = Field(None, ge=1, description="last point in the material")
    correction_pass: int = Field(0, ge=0, description="corrections the points have had")
    waypoints: Annotated[tuple[PathPoint, ...], Repeated("waypoint")] = ()
    targets: Annotated[tuple[PathPoint, ...], Repeated("target")] = ()

    def check(self, state: SequenceState) -> None:
        if len(self.waypoints) < 2:
            state.error(self, f"{self.label} needs at least two <waypoint> elements")
            return
        if self.targets and len(self.targets) != len(self.waypoints):
            state.error(
                self,
                f"{self.label} has {len(self.waypoints)} <waypoint> and {len(self.targets)} "
                "<target>: a corrected program keeps one target per waypoint",
            )
        n = len(self.waypoints)
        first, last = self.cut_from or 1, self.cut_to or n
        if not 1 <= first < last <= n:
            state.error(
                self,
                f"{self.label}: cut-from={first} and cut-to={last} must number points "
                f"1 ≤ cut-from < cut-to ≤ {n}",
            )
        for k in range(1, n):
            if self.waypoints[k].pose.position_m == self.waypoints[k - 1].pose.position_m:
                state.error(
                    self.waypoints[k].sourceline or self,
                    f"{self.label}: point {k + 1} is where point {k} is; a path moves "
                    "between consecutive points",
                )
        if self.pause_s < 0.5:
            state.warning(
                self,
                f"{self.label}: a pause of {self.pause_s:g} s is too short to synchronise "
                "the measurement on (seed 3.3.1 uses 2 s); cell correct needs 0.5 s or more",
            )
        state.require_robot_free_to_move(self)
        state.require_reflector_on_robot(self)
        state.require_point_available(self, self.point)
        if self.spindle and state.tool not in ("unknown", "spindle"):
            state.error(
                self,
                f'{self.label} runs the spindle (spindle="true"), but the chuck holds '
                f"{state.tool}: mount the spindle first",
            )
        for k, path_point in enumerate(self.waypoints):
            what = f"point {k + 1} (line {path_point.sourceline})"
            state.require_reachable(self, what, path_point.pose.to_pose(), self.point)

    @property
    def cut(self) -> tuple[int, int] | None:
        """The machining part as 0-based point indices, None for the whole path."""
        if self.cut_from is None and self.cut_to is None:
            return None
        return (self.cut_from or 1) - 1, (self.cut_to or len(self.waypoints)) - 1

    def summary(self) -> str:
        corrected = f", correction {self.correction_pass}" if self.correction_pass else ""
        return (
            f"{self.point} through {len(self.waypoints)} points at "
            f"{self.speed_mps * 60e3:.0f} mm/min{corrected}"
        )
