"""Robot models: the kinematic model of the cell's robot, from its description.

`robot_model` gives the `cell.kinematics.SerialArm` that the cell description names:
a shipped model (`cell.robots.catalog`: the IRB4400 of thesis app. B, the KUKA
KR120 R2500 PRO), a DH table given in the description, or a URDF file read through
yourdfpy (`cell.robots.urdf`).
"""

from __future__ import annotations

from cell.robots.model import robot_model

__all__ = ["robot_model"]
