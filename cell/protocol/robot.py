"""The robot's stream and commands."""

from __future__ import annotations

from typing import Annotated

from pydantic import AliasChoices, Field

from cell.pose_model import PoseModel
from cell.protocol.messages import Message, Name, StreamMessage, Text, bounded_vector

__all__ = [
    "Heartbeat",
    "Joints6",
    "LeaseGrant",
    "LeaseRelease",
    "LeaseRequest",
    "MotionResult",
    "MoveRequest",
    "RobotState",
    "SetTool",
    "SoftServo",
]

LeaseId = Annotated[str, Field(max_length=64, description="the cell's lease, from `lease`")]

Percent = Annotated[float, Field(ge=0.0, le=100.0)]

Radians = Annotated[float, Field(ge=-20.0, le=20.0)]
"""A joint angle: no industrial axis turns more than ±3 turns (±20 rad); beyond is garbage."""

Joints6 = Annotated[
    tuple[Radians, Radians, Radians, Radians, Radians, Radians],
    Field(description="axes 1-6, rad"),
]


class RobotState(StreamMessage):
    """The robot controller's report: reported flange pose in base, joints and status."""

    T_base_flange: PoseModel = Field(description="reported flange pose (TCP0) in base")
    joints_rad: Joints6
    moving: bool
    settled: bool = Field(description="standing still at a fine point, servo settled")
    tool: Name = "tool0"
    soft_servo: bool = False
    fault: Text | None = Field(None, description="why the controller is faulted, or None")


class MoveRequest(Message):
    """Commands ``move_l`` (linear) and ``move_j`` (joint interpolated) to a flange target.

    ``zone_m`` None is a fine point: the reply comes when the robot stands
    still and settled there. ``configuration`` is ABB confdata (cf1, cf4, cf6,
    cfx); None leaves the choice to the controller (ConfL\\Off).
    """

    T_base_flange: PoseModel = Field(description="target flange pose (TCP0) in base")
    speed_mps: float = Field(
        gt=0.0,
        le=10.0,
        description="TCP speed, m/s",
        validation_alias=AliasChoices("speed_mps", "speed_m_s"),  # speed_m_s: protocol < 1.3
    )
    speed_rad_s: float | None = Field(
        None, gt=0.0, le=20.0, description="reorientation speed, rad/s"
    )
    zone_m: float | None = Field(
        None, ge=0.0, le=1.0, description="corner zone radius, m; None = fine"
    )
    configuration: tuple[int, int, int, int] | None = None
    lease: LeaseId = ""


class MotionResult(Message):
    """The answer to a move: where the robot reports it ended, and how long it took."""

    T_base_flange: PoseModel
    joints_rad: Joints6
    duration_s: float = Field(ge=0.0)


class SetTool(Message):
    """Command ``set_tool``: the active tool (ABB tooldata: frame and load)."""

    name: Name
    T_flange_tool: PoseModel = PoseModel(position_m=(0.0, 0.0, 0.0))
    mass_kg: float = Field(0.0, ge=0.0, le=10_000.0)
    cog_m: bounded_vector(10.0, "m") = Field(  # type: ignore[valid-type]
        (0.0, 0.0, 0.0), description="centre of gravity in flange, m"
    )
    lease: LeaseId = ""


class SoftServo(Message):
    """Command ``soft_servo``: ABB SoftAct/SoftDeact; softness 0-100 % per axis (thesis app. A).

    Activating or deactivating takes about 0.5 s (thesis app. A); the agent
    replies when it has.
    """

    active: bool
    softness_percent: tuple[Percent, Percent, Percent, Percent, Percent, Percent] = (
        70.0,
        100.0,
        100.0,
        100.0,
        100.0,
        100.0,
    )
    lease: LeaseId = ""


class LeaseRequest(Message):
    """Command ``lease``: take the cell's exclusive lease before moving anything (1.4).

    The robot agent grants one lease at a time. Its holder renews it with `Heartbeat`
    messages; a lease whose heartbeat stops for `LeaseGrant.ttl_s` lapses, and one whose
    holder's liveliness token vanishes ends at once. A second holder is refused with
    code ``held``, naming who holds the cell and since when.
    """

    holder: Name = Field(description="the controller's liveliness id, e.g. controller/ws1-4242")
    host: Name = ""
    pid: int = Field(0, ge=0)
    run: Name = Field("", description="the run it is for, if any")


class LeaseGrant(Message):
    """The answer to ``lease``: the lease's id and the rules its holder keeps."""

    lease: LeaseId
    holder: Name
    host: Name = ""
    pid: int = Field(0, ge=0)
    run: Name = ""
    since: float = Field(description="when it was granted, UTC seconds since the epoch")
    ttl_s: float = Field(gt=0.0, description="it lapses after this long without a heartbeat")
    heartbeat_s: float = Field(gt=0.0, description="the holder sends a heartbeat this often")
    watchdog_s: float = Field(
        gt=0.0, description="a motion stops after this long without a heartbeat"
    )


class LeaseRelease(Message):
    """Command ``release``: give the lease back (a run ended)."""

    lease: LeaseId


class Heartbeat(StreamMessage):
    """The lease holder's cyclic heartbeat to the robot, on ``robot/<id>/heartbeat`` (1.4).

    It renews the lease, and during a motion it is its watchdog: when none has come for
    `LeaseGrant.watchdog_s` the robot stops, whatever other controllers hold tokens.
    """

    lease: LeaseId
    holder: Name
