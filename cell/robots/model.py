"""The kinematic model a cell description names (`cell.celldesc.RobotSpec`)."""

from __future__ import annotations

import numpy as np

from cell.celldesc import RobotSpec
from cell.kinematics import DHLink, SerialArm

__all__ = ["robot_model"]


def robot_model(spec: RobotSpec) -> SerialArm:
    """The nominal `SerialArm` of the cell's robot: shipped, DH table or URDF.

    Raises `ValueError` (a `cell.robots.chain.ChainError` for a URDF) naming what is wrong.
    """
    from cell.robots.catalog import MODELS

    kinematics = spec.kinematics
    if kinematics is None:
        return MODELS[spec.model]()
    if kinematics.dh is not None:
        links = [
            DHLink(k.alpha_rad, k.a_m, k.d_m, k.offset_rad, k.q_min_rad, k.q_max_rad)
            for k in kinematics.dh
        ]
        coupling = None if kinematics.coupling is None else np.array(kinematics.coupling)
        return SerialArm(links, coupling=coupling, name=spec.model)
    from cell.robots.urdf import arm_from_urdf

    assert kinematics.urdf is not None
    return arm_from_urdf(
        kinematics.urdf,
        kinematics.base_link,
        kinematics.tip_link,
        coupling=kinematics.coupling,
        q_limits_rad=kinematics.q_limits_rad,
        name=spec.model,
    )
