"""The robot's path motion and its real-time loop: commands and the loop's state stream.

The controller commands a tool path (``move_path``) and arms the loop that corrects it every
cycle in the robot agent's process (``realtime_start`` / ``realtime_stop``); the loop
publishes its state on ``robot/<id>/realtime`` (`Keys.realtime`) for the controller and the
dashboard. The law is `cell.realtime`, the feed-forward `cell.reversal`; the agent's side is
`devices.robot.realtime` (docs/realtime.md).
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from cell.path import Arc, Line, ToolPath
from cell.pose_model import MAX_POSITION_M, PoseModel, QuatWXYZ
from cell.protocol.messages import Message, Name, StreamMessage, Text
from cell.protocol.robot import LeaseId
from cell.realtime import RealtimeConfig
from cell.reversal import ReversalModel

__all__ = [
    "ArcModel",
    "LineModel",
    "MovePath",
    "PathModel",
    "RealtimeStart",
    "RealtimeState",
    "RealtimeSummary",
]

MAX_SEGMENTS = 10_000
"""The most segments one path message carries."""

Coordinate = Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
Point3 = tuple[Coordinate, Coordinate, Coordinate]
"""A point of the cell, m: no component beyond 10 km (as `PoseModel`)."""
Offset = Annotated[float, Field(ge=-1.0, le=1.0)]
Offset3 = tuple[Offset, Offset, Offset]
"""A loop's error, correction or feed-forward, m or rad: beyond ±1 is no correction."""
Unit = Annotated[float, Field(ge=-1e3, le=1e3)]
Count = Annotated[int, Field(ge=0, le=2**53)]
Seconds = Annotated[float, Field(ge=0.0, le=1e6)]
Meters = Annotated[float, Field(ge=0.0, le=1e5)]  # two points of the cell are this close
Interval = Annotated[float, Field(ge=-1e6, le=1e6)]
Percentiles = Annotated[dict[Name, Interval], Field(max_length=8)]
"""A distribution by its percentiles (p50, p99, p99.9, max), s: signed, as a latency
between two clocks may be."""


class LineModel(Message):
    kind: Literal["line"] = "line"
    start_m: Point3
    end_m: Point3


class ArcModel(Message):
    """An arc about ``centre_m`` from ``start_m``, turning ``sweep_rad`` about ``normal``."""

    kind: Literal["arc"] = "arc"
    centre_m: Point3
    start_m: Point3
    normal: tuple[Unit, Unit, Unit]
    sweep_rad: float = Field(ge=-1e3, le=1e3, description="signed about the normal")


Segment = Annotated[LineModel | ArcModel, Field(discriminator="kind")]


class PathModel(Message):
    """A `cell.path.ToolPath` on the wire: segments and the tool's orientation at their ends."""

    segments: list[Segment] = Field(min_length=1, max_length=MAX_SEGMENTS)
    quat_wxyz: list[QuatWXYZ] = Field(
        max_length=MAX_SEGMENTS + 1, description="one more than the segments"
    )

    @model_validator(mode="after")
    def _one_rotation_per_joint(self) -> PathModel:
        if len(self.quat_wxyz) != len(self.segments) + 1:
            raise ValueError(
                f"a path of {len(self.segments)} segments needs {len(self.segments) + 1} "
                f"orientations, got {len(self.quat_wxyz)}"
            )
        return self

    def to_path(self) -> ToolPath:
        from scipy.spatial.transform import Rotation

        segments: list[Line | Arc] = []
        for seg in self.segments:
            if isinstance(seg, LineModel):
                segments.append(Line(np.array(seg.start_m), np.array(seg.end_m)))
            else:
                segments.append(
                    Arc(
                        np.array(seg.centre_m),
                        np.array(seg.start_m),
                        np.array(seg.normal),
                        seg.sweep_rad,
                    )
                )
        rotations = Rotation.from_quat(np.array(self.quat_wxyz), scalar_first=True).as_matrix()
        return ToolPath(segments, rotations)

    @classmethod
    def from_path(cls, path: ToolPath) -> PathModel:
        segments: list[LineModel | ArcModel] = []
        for seg in path.segments:
            if isinstance(seg, Line):
                segments.append(LineModel(start_m=_v(seg.start), end_m=_v(seg.end)))
            else:
                segments.append(
                    ArcModel(
                        centre_m=_v(seg.centre),
                        start_m=_v(seg.start),
                        normal=_v(seg.normal),
                        sweep_rad=seg.sweep_rad,
                    )
                )
        quats = path.rotations.as_quat(scalar_first=True)
        return cls(segments=segments, quat_wxyz=[tuple(float(x) for x in q) for q in quats])


def _v(a: np.ndarray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


class MovePath(Message):
    """Command ``move_path``: the TCP along a path in base at a feed; the reply (a
    `MotionResult`) comes at the path's end, or ``reply_err`` as for a move."""

    path: PathModel
    T_flange_tcp: PoseModel = Field(description="the tool point the path is for")
    speed_mps: float = Field(gt=0.0, le=10.0, description="feed along the path, m/s")
    accel_mps2: float | None = Field(None, gt=0.0, le=100.0, description="path acceleration")
    lease: LeaseId = ""


class RealtimeStart(Message):
    """Command ``realtime_start``: arm the real-time loop on the tracker's stream.

    ``T_world_base`` and ``T_flange_target`` are the controller's calibrations (the base in
    the tracker frame; the SMR or reflector on the flange). The loop runs until
    ``realtime_stop`` (or a stale stream stops it), at rest as in motion; since it moves the
    robot at rest too, it needs the cell's lease (1.5), and it ends with the lease (during a
    motion, with its heartbeat), its holder or an e-stop.
    """

    config: RealtimeConfig = RealtimeConfig()
    T_world_base: PoseModel
    T_flange_target: PoseModel
    tracker: Name = Field("t1", description="the tracker whose stream feeds the loop")
    target: Name = Field(
        "reflector", description="its target on the robot (samples of others are dropped)"
    )
    feed_forward: ReversalModel | None = None
    record: bool = Field(False, description="keep the cycles for the summary (identification)")
    lease: LeaseId = ""


class RealtimeState(StreamMessage):
    """The loop's state, published at 50 Hz while it is armed (``robot/<id>/realtime``)."""

    state: Literal["off", "waiting", "active", "hold", "stop"]
    error_m: Offset3 = (0.0, 0.0, 0.0)
    error_norm_m: float = Field(0.0, ge=0.0, le=2.0)
    path_mode: bool = False
    correction_m: Offset3 = (0.0, 0.0, 0.0)
    correction_rad: Offset3 = (0.0, 0.0, 0.0)
    feed_forward_m: Offset3 = (0.0, 0.0, 0.0)
    override: float = Field(1.0, ge=0.0, le=1.0)
    age_s: Seconds | None = Field(None, description="age of the newest measurement")
    cycles: Count = 0
    late_cycles: Count = Field(0, description="cycles whose correction missed the deadline")
    stale_cycles: Count = 0
    dropped_samples: Count = 0
    compute_p99_s: Seconds | None = None
    latency_p50_s: Interval | None = Field(None, description="tracker sample to correction")


class RealtimeSummary(Message):
    """The answer to ``realtime_stop``: what the loop did while it was armed."""

    cycles: Count
    late_cycles: Count
    stale_cycles: Count
    dropped_samples: Count
    error_rms_m: Meters
    error_p95_m: Meters
    error_max_m: Meters
    period_s: Percentiles = Field(default_factory=dict, description="p50, p99, p99.9, max")
    compute_s: Percentiles = Field(default_factory=dict)
    latency_s: Percentiles = Field(default_factory=dict, description="sample to correction")
    stopped: Text | None = Field(None, description="why the loop stopped the path, if it did")
    identified: ReversalModel | None = None
