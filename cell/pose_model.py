"""A pose as data: the pydantic form of `cell.geometry.Pose` for files, messages and reports."""

from __future__ import annotations

import math
import sys
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator

from cell.geometry import QUATERNION_NORM_TOLERANCE, Pose, check_position, check_quaternion

Vector3 = Annotated[tuple[float, float, float], Field(description="x, y, z in metres")]
QuatWXYZ = Annotated[
    tuple[float, float, float, float], Field(description="scalar-first unit quaternion")
]


_UNIT_TO_ROUNDING = 4 * sys.float_info.epsilon


MAX_POSITION_M = 1e4
"""No pose of a cell lies 10 km from its origin; a message saying so is out of range."""


class PoseModel(BaseModel):
    """Position in metres and a scalar-first unit quaternion (q0, q1, q2, q3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_m: Vector3
    quat_wxyz: QuatWXYZ = (1.0, 0.0, 0.0, 0.0)

    # The validators check in plain Python first and call the numpy checks only to
    # word the error: every bus message with a pose is validated on decode, and
    # this makes PoseModel about 5x cheaper to validate (see `cell bench bus`).
    @field_validator("position_m")
    @classmethod
    def _finite_position(cls, value: Vector3) -> Vector3:
        if not all(math.isfinite(v) for v in value):
            check_position(value, "position_m")
        if not all(abs(v) <= MAX_POSITION_M for v in value):
            raise ValueError(
                f"position_m {value} lies more than {MAX_POSITION_M:g} m from the origin: "
                "no pose in a cell does"
            )
        return value

    @field_validator("quat_wxyz")
    @classmethod
    def _unit_quaternion(cls, value: QuatWXYZ) -> QuatWXYZ:
        w, x, y, z = value
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) <= _UNIT_TO_ROUNDING:
            return value  # already unit: keeps a decoded message bit-identical to the sent one
        if abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:  # False for NaN and inf
            return (w / norm, x / norm, y / norm, z / norm)
        q = check_quaternion(value, "quat_wxyz")  # raises, naming the problem
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def to_pose(self) -> Pose:
        return Pose.from_quat(self.position_m, self.quat_wxyz)

    @classmethod
    def from_pose(cls, pose: Pose) -> PoseModel:
        p, q = pose.position, pose.quat
        return cls.model_construct(
            position_m=(float(p[0]), float(p[1]), float(p[2])),
            quat_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        )
