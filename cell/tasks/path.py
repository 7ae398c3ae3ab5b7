"""Path tasks: the tool along a path from CAD at a feed, corrected every 4 ms (Bath seed).

One family: `PathTask` follows lines, arcs and circles (a polyline or a list of poses is
lines one after another), and `BallbarTask` is the seed's ballbar test (sec. 6.2, fig. 15),
a path of its own with the pivot, the radius and the tilt as its parameters. Both carry
the real-time loop's settings (`RealtimeTask`, `cell.realtime`): position or path error,
the dead band, the gains, automatic speed control and the reversal feed-forward. The drill
takes the same settings for continuous compensation during its feed (`DrillTask.realtime`).
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from cell.geometry import Pose
from cell.path import Arc, Line, Segment, ToolPath, circle_in_plane
from cell.pose_model import PoseModel
from cell.realtime import RealtimeConfig
from cell.tasks.checks import SequenceState
from cell.tasks.fields import Angle, Duration, Length, LocationName, Repeated, Speed
from cell.tasks.model import ControlPoint, TaskModel

__all__ = ["BallbarTask", "PathSegment", "PathTask", "RealtimeMode", "RealtimeTask"]

RealtimeMode = Literal["off", "position", "path"]


class RealtimeTask(TaskModel):
    """The real-time loop's settings (seed 5.1, 5.2, 9); defaults are the seed's."""

    realtime: RealtimeMode = Field(
        "path", description="off, position error, or path error (seed eqs. 8-13)"
    )
    dead_band_m: Length = Field(20e-6, ge=0.0, description="seed 5.1: 20 µm")
    release_m: Length | None = Field(
        5e-6, ge=0.0, description="correct on until the error is below this once past the band"
    )
    kp: float = Field(0.15, ge=0.0, lt=2.0, description="share of each error corrected")
    kd: float = Field(0.05, ge=0.0, lt=2.0)
    max_step_m: Length = Field(50e-6, gt=0.0, description="saturation of one correction")
    max_correction_m: Length = Field(3e-3, gt=0.0, description="bound of the total offset")
    asc: bool = Field(False, description="automatic speed control (seed 9)")
    feed_forward: bool = Field(
        False, description="the reversal feed-forward from the stored backlash model"
    )
    orientation: bool = Field(False, description="correct orientation too (6DOF tracker)")
    stale_stop_s: Duration = Field(
        0.1, gt=0.0, description="no new measurement this long stops the path (as RSI)"
    )

    def realtime_config(self) -> RealtimeConfig:
        if self.realtime == "off":
            raise ValueError(f"{self.label} runs without the real-time loop")
        return RealtimeConfig(
            mode=self.realtime,
            dead_band_m=self.dead_band_m,
            release_m=self.release_m,
            kp=self.kp,
            kd=self.kd,
            max_step_m=self.max_step_m,
            max_correction_m=self.max_correction_m,
            asc=self.asc,
            rotation=self.orientation,
            hold_after_s=min(0.02, self.stale_stop_s / 2.0),
            stop_after_s=self.stale_stop_s,
        )

    def check_realtime(self, state: SequenceState) -> None:
        if self.realtime != "off":
            state.require_reflector_on_robot(self)
        if self.asc and self.feed_forward:
            state.warning(
                self,
                f"{self.label} has both asc and feed-forward: the speed control then slows "
                "the spikes the feed-forward has already removed",
            )


class PathSegment(BaseModel):
    """One piece of a path, from where the previous one ended (world, the file's units).

    ``type="line"`` goes straight to its pose; ``type="arc"`` through ``via`` to its pose
    (RAPID MoveC); ``type="circle"`` turns ``turns`` times about ``centre`` in the plane
    normal to ``normal`` (negative turns: clockwise about it) and ends where it began. A
    pose's orientation, when given, is reached at the segment's end (slerped along it).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    type: Literal["line", "arc", "circle"]
    pose: PoseModel | None = None
    has_orientation: bool = False
    via_x_m: Length | None = None
    via_y_m: Length | None = None
    via_z_m: Length | None = None
    centre_x_m: Length | None = None
    centre_y_m: Length | None = None
    centre_z_m: Length | None = None
    normal_x: float = 0.0
    normal_y: float = 0.0
    normal_z: float = 1.0
    turns: float = 1.0
    sourceline: int = 0

    @model_validator(mode="before")
    @classmethod
    def _orientation_given(cls, data: object) -> object:
        if isinstance(data, dict) and isinstance(data.get("pose"), dict):
            data = {**data, "has_orientation": "quat_wxyz" in data["pose"]}
        return data

    @model_validator(mode="after")
    def _complete(self) -> PathSegment:
        if self.type in ("line", "arc") and self.pose is None:
            raise ValueError(f'a segment of type="{self.type}" needs a <position> to end at')
        if self.type == "arc" and None in (self.via_x_m, self.via_y_m, self.via_z_m):
            raise ValueError('a segment of type="arc" needs via-x, via-y and via-z')
        if self.type == "circle":
            if None in (self.centre_x_m, self.centre_y_m, self.centre_z_m):
                raise ValueError('a segment of type="circle" needs centre-x, centre-y, centre-z')
            if self.turns == 0.0:
                raise ValueError("a circle's turns must not be 0 (negative: clockwise)")
            if math.hypot(self.normal_x, self.normal_y, self.normal_z) < 1e-9:
                raise ValueError("a circle's normal must not be zero")
        return self


class PathTask(RealtimeTask):
    """Follow a path from CAD at a feed with continuous compensation (Bath sec. 5).

    The path starts at the task's pose (``point`` there, in world) and goes on through its
    ``<segment>`` elements; the robot first moves to the start, arms the loop there, then
    follows the path at ``speed`` with the loop correcting every 4 ms. ``zone`` blends the
    corners between lines (a fillet starting that far before each), else the tool stops at
    each corner.
    """

    ELEMENT = "path"

    pose: PoseModel
    segment: Annotated[tuple[PathSegment, ...], Repeated("segment")] = Field(
        min_length=1, description="the path's pieces, in order"
    )
    point: ControlPoint = "capto"
    speed_mps: Speed = Field(0.01, gt=0.0, description="the feed along the path")
    zone_m: Length = Field(0.0, ge=0.0, description="corner blend; 0 stops at corners")
    approach_speed_mps: Speed = Field(0.05, gt=0.0, description="to the path's start")

    def check(self, state: SequenceState) -> None:
        state.require_robot_free_to_move(self)
        state.require_point_available(self, self.point)
        self.check_realtime(state)
        try:
            path = self.tool_path()
        except ValueError as exc:
            state.error(self, f"{self.label}: {exc}")
            return
        for s, what in ((0.0, "the path's start"), (0.5, "its middle"), (1.0, "its end")):
            T = path.pose(s * path.length_m)
            state.require_reachable(self, what, Pose.from_matrix(T), self.point)

    def tool_path(self) -> ToolPath:
        """The path of the point in world."""
        start = self.pose.to_pose().matrix
        position, rotation = start[:3, 3], start[:3, :3]
        segments: list[Segment] = []
        rotations = [rotation]
        for seg in self.segment:
            if seg.type == "circle":
                centre = np.array([seg.centre_x_m, seg.centre_y_m, seg.centre_z_m], dtype=float)
                normal = np.array([seg.normal_x, seg.normal_y, seg.normal_z])
                normal = normal / np.linalg.norm(normal)
                radial = position - centre
                radial = radial - float(radial @ normal) * normal
                if np.linalg.norm(radial) < 1e-6:
                    raise ValueError(
                        f"line {seg.sourceline}: the circle's centre lies on its own start, "
                        "give a centre off the path's current point"
                    )
                arc = circle_in_plane(
                    centre + float((position - centre) @ normal) * normal,
                    float(np.linalg.norm(radial)),
                    normal,
                    radial,
                    2.0 * math.pi * seg.turns,
                )
                segments.append(arc)
                rotations.append(rotation)
                position = arc.end
                continue
            assert seg.pose is not None
            end = seg.pose.to_pose().matrix
            target_rotation = end[:3, :3] if seg.has_orientation else rotation
            if seg.type == "line":
                segments.append(Line(position, end[:3, 3]))
            else:
                via = np.array([seg.via_x_m, seg.via_y_m, seg.via_z_m], dtype=float)
                segments.append(Arc.through(position, via, end[:3, 3]))
            rotations.append(target_rotation)
            position, rotation = end[:3, 3], target_rotation
        if self.zone_m > 0.0 and all(isinstance(s, Line) for s in segments):
            poses = [np.eye(4) for _ in range(len(segments) + 1)]
            for i, R in enumerate(rotations):
                poses[i][:3, :3] = R
            poses[0][:3, 3] = segments[0].start
            for i, s in enumerate(segments):
                poses[i + 1][:3, 3] = s.end
            return ToolPath.polyline(poses, self.zone_m)
        return ToolPath(segments, np.array(rotations))

    def summary(self) -> str:
        kinds = ", ".join(s.type for s in self.segment)
        return (
            f"{self.point} along {kinds} at {self.speed_mps * 6e4:g} mm/min, {self.realtime} error"
        )


class BallbarTask(RealtimeTask):
    """The seed's ballbar test (sec. 6.2, fig. 15): circles about a pivot at a feed.

    The ballbar's tool ball sits ``tool-length`` out of the tool clamped in the chuck
    (``point`` capto). Its circles of ``radius`` lie in a plane tilted ``tilt`` away from
    the robot about the pivot (``pivot``, a location, or an inline position); each run is
    ``circles`` counter-clockwise, a pause, then as many clockwise. The ballbar itself is an
    instrument of the simulation: in a simulated cell the report adds what it read, as
    simulation truth; the controller's loop never sees it.
    """

    ELEMENT = "ballbar"

    pivot: LocationName | None = Field(None, description="where the pivot ball stands")
    pose: PoseModel | None = Field(None, description="or the pivot inline (world)")
    radius_m: Length = Field(0.6, gt=0.0, description="the ballbar's length")
    tilt_rad: Angle = Field(math.radians(45.0), ge=0.0, le=math.pi / 2)
    lean_rad: Angle = Field(
        math.radians(60.0), ge=0.0, lt=math.pi / 2, description="the tool off the plane's normal"
    )
    direction: Literal["ccw-cw", "ccw", "cw"] = "ccw-cw"
    circles: float = Field(2.0, gt=0.0, le=10.0, description="turns per direction (seed: 2)")
    speed_mps: Speed = Field(1000 / 60_000, gt=0.0, description="feed: seed 250-1000 mm/min")
    pause_s: Duration = Field(4.0, ge=0.0, description="between the directions (fig. 15)")
    tool_length_m: Length = Field(0.10, gt=0.0, description="the ball out of the tool's face")
    approach_speed_mps: Speed = Field(0.05, gt=0.0)
    POINT: ClassVar[str] = "capto"

    def check(self, state: SequenceState) -> None:
        state.require_robot_free_to_move(self)
        self.check_realtime(state)
        state.target_pose(self, self.pivot, self.pose, "pivot")

    def directions(self) -> tuple[float, ...]:
        return {"ccw-cw": (1.0, -1.0), "ccw": (1.0,), "cw": (-1.0,)}[self.direction]

    def circle(self, pivot_world: np.ndarray, T_world_base: Pose, direction: float) -> ToolPath:
        """The ball's circle in world: tilted about the robot base's y axis, away from it."""
        R = T_world_base.rotation_matrix
        t = self.tilt_rad
        normal = R @ np.array([-math.sin(t), 0.0, math.cos(t)])
        start = R @ np.array([math.cos(t), 0.0, math.sin(t)])
        z = -normal * math.cos(self.lean_rad) - R @ np.array([0.0, 0.0, 1.0]) * math.sin(
            self.lean_rad
        )
        z /= np.linalg.norm(z)
        x = R @ np.array([0.0, 1.0, 0.0])
        y = np.cross(z, x)
        x = np.cross(y, z)
        arc = circle_in_plane(
            pivot_world, self.radius_m, normal, start, direction * 2.0 * math.pi * self.circles
        )
        return ToolPath.constant([arc], np.column_stack([x, y, z]))

    def summary(self) -> str:
        return (
            f"{self.radius_m * 1e3:g} mm ballbar, {self.direction} ×{self.circles:g} at "
            f"{self.speed_mps * 6e4:g} mm/min, {self.realtime} error"
        )
