"""Whether the robot can put a control point on a world target within its joint limits.

Targets in task files are in world (tracker) coordinates. The arm's inverse
kinematics works on the flange in base coordinates, so a target is carried
through the base placement and the tool offset first:
T_base_flange = T_world_base⁻¹ · T_world_point · T_flange_point⁻¹.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from cell.geometry import Pose

if TYPE_CHECKING:
    from cell.celldesc import CellDescription

InverseKinematics = Callable[[Pose], object]
"""Takes T_base_flange and returns joint angles, or raises `ValueError` saying why not.

`cell.kinematics.SerialArm.inverse` has this shape: its `UnreachableError` and
`JointLimitError` are `KinematicsError(ValueError)` and name the joint.
"""


def T_base_flange_for(T_world_base: Pose, T_world_point: Pose, T_flange_point: Pose) -> Pose:
    """The flange pose that puts the point on its world target."""
    return T_world_base.inv() @ T_world_point @ T_flange_point.inv()


def reach_problem(
    inverse: InverseKinematics, T_world_base: Pose, T_world_point: Pose, T_flange_point: Pose
) -> ValueError | None:
    """None when the arm reaches the target, else the kinematics' error saying why not."""
    try:
        inverse(T_base_flange_for(T_world_base, T_world_point, T_flange_point))
    except ValueError as exc:
        return exc
    return None


def default_inverse_kinematics(cell: CellDescription | None = None) -> InverseKinematics | None:
    """The inverse kinematics of the cell's robot model (`cell.robots`), for checks before
    a run; the default cell's robot when ``cell`` is None."""
    from cell.celldesc import RobotSpec
    from cell.robots import robot_model

    arm = robot_model(cell.robot if cell is not None else RobotSpec())
    return lambda T_base_flange: arm.inverse(T_base_flange)
