"""The robot's stream and commands."""

from __future__ import annotations

from typing import Annotated

from pydantic import AliasChoices, Field

from cell.pose_model import PoseModel, Vector3
from cell.protocol.messages import Message, StreamMessage

__all__ = [
    "Joints6",
    "MotionResult",
    "MoveRequest",
    "PathRequest",
    "RobotState",
    "SetTool",
    "SoftServo",
]

Joints6 = Annotated[
    tuple[float, float, float, float, float, float], Field(description="axes 1-6, rad")
]


class RobotState(StreamMessage):
    """The robot controller's report: reported flange pose in base, joints and status."""

    T_base_flange: PoseModel = Field(description="reported flange pose (TCP0) in base")
    joints_rad: Joints6
    moving: bool
    settled: bool = Field(description="standing still at a fine point, servo settled")
    tool: str = "tool0"
    soft_servo: bool = False
    fault: str | None = Field(None, description="why the controller is faulted, or None")


class MoveRequest(Message):
    """Commands ``move_l`` (linear) and ``move_j`` (joint interpolated) to a flange target.

    ``zone_m`` None is a fine point: the reply comes when the robot stands
    still and settled there. ``configuration`` is ABB confdata (cf1, cf4, cf6,
    cfx); None leaves the choice to the controller (ConfL\\Off).
    """

    T_base_flange: PoseModel = Field(description="target flange pose (TCP0) in base")
    speed_mps: float = Field(
        gt=0.0,
        description="TCP speed, m/s",
        validation_alias=AliasChoices("speed_mps", "speed_m_s"),  # speed_m_s: protocol < 1.3
    )
    speed_rad_s: float | None = Field(None, gt=0.0, description="reorientation speed, rad/s")
    zone_m: float | None = Field(None, ge=0.0, description="corner zone radius, m; None = fine")
    configuration: tuple[int, int, int, int] | None = None


class PathRequest(Message):
    """Command ``move_path``: MoveL through every flange target without stopping at them.

    An NC program of close points runs this way (seed 002, 3.3.4): the controller blends
    them at the feed ``speed_mps``, ramping the speed up at the start and down at the end
    at ``accel_mps2``. The path starts where the robot stands; the reply comes when it has
    reached the last target (``zone_m`` as for ``move_l``). Protocol 1.4.
    """

    targets: list[PoseModel] = Field(
        min_length=1, description="flange poses (TCP0) in base, after the start"
    )
    speed_mps: float = Field(gt=0.0, description="TCP speed along the path, m/s")
    accel_mps2: float = Field(
        2.0, gt=0.0, description="speed ramp at the path's start and end, m/s²"
    )
    zone_m: float | None = Field(None, ge=0.0, description="at the last target; None = fine")


class MotionResult(Message):
    """The answer to a move: where the robot reports it ended, and how long it took."""

    T_base_flange: PoseModel
    joints_rad: Joints6
    duration_s: float = Field(ge=0.0)


class SetTool(Message):
    """Command ``set_tool``: the active tool (ABB tooldata: frame and load)."""

    name: str
    T_flange_tool: PoseModel = PoseModel(position_m=(0.0, 0.0, 0.0))
    mass_kg: float = Field(0.0, ge=0.0)
    cog_m: Vector3 = Field((0.0, 0.0, 0.0), description="centre of gravity in flange, m")


class SoftServo(Message):
    """Command ``soft_servo``: ABB SoftAct/SoftDeact; softness 0-100 % per axis (thesis app. A).

    Activating or deactivating takes about 0.5 s (thesis app. A); the agent
    replies when it has.
    """

    active: bool
    softness_percent: tuple[float, float, float, float, float, float] = (
        70.0,
        100.0,
        100.0,
        100.0,
        100.0,
        100.0,
    )
