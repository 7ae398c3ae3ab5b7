"""Before each motion that carries a docked, unlocked module: within its travel and the
robot's docked excursion (`cell.travel`), or nothing moves.

`cell validate` checks the planned targets; this checks what is commanded, the first
uncompensated approach and every correction of the loop, since the measured module and
the calibrations may put them elsewhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cell.celldesc import RobotSpec
from cell.controller.errors import ControllerError
from cell.geometry import Pose
from cell.kinematics import KinematicsError, SerialArm
from cell.robots import robot_model
from cell.travel import describe, joint_excess, module_excess

if TYPE_CHECKING:
    from cell.controller.chain import PointChain
    from cell.controller.context import ControllerContext

__all__ = ["guard_carried_module"]


_ARMS: list[tuple[RobotSpec, SerialArm]] = []


def _arm(spec: RobotSpec) -> SerialArm:
    """The nominal kinematics of the robot the cell description names (built once a spec)."""
    for known, arm in _ARMS:
        if known is spec:
            return arm
    arm = robot_model(spec)
    _ARMS[:] = [*_ARMS[-3:], (spec, arm)]
    return arm


def guard_carried_module(
    context: ControllerContext,
    chain: PointChain,
    T_world_P: Pose,
    what: str,
    *,
    measured: Pose | None = None,
    reported: Pose | None = None,
) -> None:
    """Raise `ControllerError` (code ``travel``) if commanding P to ``T_world_P`` (as the
    robot's model places it) would take the docked, unlocked module beyond its travel or
    turn an axis beyond its excursion.

    With the tracker's ``measured`` L and the ``reported`` R of P where it stands, the
    module goes where L goes when the robot moves from R to the target: T_world_P · R⁻¹ · L.
    """
    plant = context.plant
    module = plant.docked
    if module is None or module not in plant.unlocked or chain.point != "capto":
        return
    cell = context.relations.cell
    spec = cell.module(module)
    units = context.sequence
    if spec.capto is not None:
        there = T_world_P
        if measured is not None and reported is not None:
            there = T_world_P @ reported.inv() @ measured
        excess = module_excess(spec.capto.to_pose(), there, spec.travel_range)
        if excess:
            raise ControllerError(
                f"{what} would take {module} beyond its travel about its installed pose: "
                f"{describe(excess, units.length_unit, units.angle_unit)}; nothing moved",
                code="travel",
            )
    robot = context.clients.robot
    joints = np.asarray(robot.state().joints_rad, dtype=float)
    if plant.docked_joints is None:
        plant.docked_joints = joints  # the first motion since the docking starts from it
    try:
        target = _arm(cell.robot).inverse(chain.command(T_world_P), near=joints)
    except KinematicsError:
        return  # the robot refuses it itself, with its reason
    excess = joint_excess(plant.docked_joints, target, cell.robot.docked_joint_excursion_rad)
    if excess:
        raise ControllerError(
            f"{what} would turn the robot holding {module} "
            f"{describe(excess, angle_unit=units.angle_unit)} from where it docked "
            "(robot.docked_joint_excursion_rad); nothing moved",
            code="travel",
        )
