"""The robot models shipped with the product, by the name a cell description gives.

- ``IRB4400``: ABB IRB4400, thesis app. B (`cell.kinematics.irb4400`), verified there
  against the S4 controller to 1e-3°.
- ``KR120R2500PRO``: KUKA KR120 R2500 PRO, the Bath cell's robot (seed 000, 2). Its
  geometry and axis limits are the joint origins, axes and limits of the public
  ROS-Industrial support package (``ros-industrial/kuka_experimental``,
  ``kuka_kr120_support/urdf/kr120r2500pro_macro.xacro``): A1 at 675 mm, A2 350 mm ahead,
  A3 1150 mm above A2, the wrist 1000 mm ahead of A3 and 41 mm below it, the flange
  215 mm ahead of the wrist; A1, A4, A6 turn about −z, −x, −x. The flange frame is
  that package's ``tool0`` (z out of the flange). The DH table below is what
  `cell.robots.chain.arm_from_chain` finds for that chain (tests/test_robots.py holds
  the two to the same kinematics). Not verified against a KR C4 here.

- ``KR6R900SIXX``: KUKA KR6 R900 sixx, a KR6 of seed 004 (which does not say which KR6:
  load another from its URDF, `cell.robots.urdf`). From the same package
  (``kuka_kr6_support/urdf/kr6r900sixx_macro.xacro``): A1 at 400 mm, A2 25 mm ahead,
  A3 455 mm above A2, the wrist 420 mm ahead of A3 and 35 mm above it, the flange 80 mm
  ahead of the wrist; the same axis senses as the KR120. Checked against that chain
  (tests/test_robots.py), not against a KR C4.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from cell.kinematics import DHLink, SerialArm, irb4400

__all__ = ["MODELS", "kr6r900sixx", "kr120r2500pro"]

_DEG = math.pi / 180.0


def kr120r2500pro() -> SerialArm:
    """The nominal KUKA KR120 R2500 PRO (m, rad); q are the KR C4's axis angles A1..A6."""
    pi = math.pi
    links = [
        DHLink(alpha=-pi / 2, a=0.35, d=0.675, offset=0.0, q_min=-185 * _DEG, q_max=185 * _DEG),
        DHLink(alpha=0.0, a=1.15, d=0.0, offset=0.0, q_min=-155 * _DEG, q_max=35 * _DEG),
        DHLink(alpha=-pi / 2, a=0.041, d=0.0, offset=pi / 2, q_min=-130 * _DEG, q_max=154 * _DEG),
        DHLink(alpha=pi / 2, a=0.0, d=-1.0, offset=0.0, q_min=-350 * _DEG, q_max=350 * _DEG),
        DHLink(alpha=-pi / 2, a=0.0, d=0.0, offset=pi, q_min=-130 * _DEG, q_max=130 * _DEG),
        DHLink(alpha=0.0, a=0.0, d=0.215, offset=pi, q_min=-350 * _DEG, q_max=350 * _DEG),
    ]
    return SerialArm(links, coupling=np.diag([-1.0, 1, 1, 1, 1, -1]), name="KR120R2500PRO")


def kr6r900sixx() -> SerialArm:
    """The nominal KUKA KR6 R900 sixx (m, rad); q are the KR C4's axis angles A1..A6."""
    pi = math.pi
    links = [
        DHLink(alpha=-pi / 2, a=0.025, d=0.4, offset=0.0, q_min=-170 * _DEG, q_max=170 * _DEG),
        DHLink(alpha=0.0, a=0.455, d=0.0, offset=0.0, q_min=-190 * _DEG, q_max=45 * _DEG),
        DHLink(alpha=-pi / 2, a=-0.035, d=0.0, offset=pi / 2, q_min=-120 * _DEG, q_max=156 * _DEG),
        DHLink(alpha=pi / 2, a=0.0, d=-0.42, offset=0.0, q_min=-185 * _DEG, q_max=185 * _DEG),
        DHLink(alpha=-pi / 2, a=0.0, d=0.0, offset=pi, q_min=-120 * _DEG, q_max=120 * _DEG),
        DHLink(alpha=0.0, a=0.0, d=0.08, offset=pi, q_min=-350 * _DEG, q_max=350 * _DEG),
    ]
    return SerialArm(links, coupling=np.diag([-1.0, 1, 1, 1, 1, -1]), name="KR6R900SIXX")


MODELS: dict[str, Callable[[], SerialArm]] = {
    "IRB4400": irb4400,
    "KR120R2500PRO": kr120r2500pro,
    "KR6R900SIXX": kr6r900sixx,
}
"""Shipped models by name: a factory each (a `SerialArm` is immutable, but cheap to build)."""
