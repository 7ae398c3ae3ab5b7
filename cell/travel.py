"""Where a module may be taken: its travel about its installed pose, and the robot's joints
while it holds one (the cell description's ``travel`` and ``docked_joint_excursion_rad``).

A hexapod or pogo stick moves only so far about where it is installed; the robot that
drags it must not turn an axis far from where it docked (a wrong angle unit would turn the
docked, unlocked module half a turn). Both are checked before anything moves and before
each motion of a docked module. Pure: poses and joint angles in, the excesses out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cell.celldesc import Travel
from cell.geometry import Pose

__all__ = ["Excess", "describe", "joint_excess", "module_excess"]

AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class Excess:
    """One axis beyond its limit: the value reached and the ± limit, SI."""

    axis: str
    value: float
    limit: float
    angular: bool


def module_excess(installed: Pose, target: Pose, travel: Travel) -> list[Excess]:
    """The axes on which ``target`` (T_world_capto) lies outside ``travel`` about ``installed``.

    The offset T_installed⁻¹ · T_target is taken in the installed capto's frame: its
    translation and its rotation vector's components, each against its ± limit.
    """
    offset = installed.inv() @ target
    values = [*offset.position, *offset.rotvec]
    limits = [*travel.position_m, *travel.rotation_rad]
    return [
        Excess(axis, float(value), float(limit), index >= 3)
        for index, (axis, value, limit) in enumerate(zip(AXES, values, limits, strict=True))
        if abs(value) > limit
    ]


def joint_excess(
    docked_rad: ArrayLike, joints_rad: ArrayLike, excursion_rad: Sequence[float]
) -> list[Excess]:
    """The axes that would turn more than their excursion from the docking angles."""
    delta = np.asarray(joints_rad, dtype=float) - np.asarray(docked_rad, dtype=float)
    return [
        Excess(f"axis {i + 1}", float(d), float(limit), True)
        for i, (d, limit) in enumerate(zip(delta, excursion_rad, strict=True))
        if abs(d) > limit
    ]


def format_length(value_m: float, unit: str = "mm") -> str:
    return f"{value_m:.4g} m" if unit == "m" else f"{value_m * 1e3:.4g} mm"


def format_angle(value_rad: float, unit: str = "rad") -> str:
    return f"{math.degrees(value_rad):.4g}°" if unit == "deg" else f"{value_rad:.4g} rad"


def describe(excesses: Sequence[Excess], length_unit: str = "mm", angle_unit: str = "rad") -> str:
    """``rz 3.09 rad (travel ±0.0873 rad), x 31.2 mm (±25 mm)``, in the file's units."""
    parts = []
    for e in excesses:
        fmt = format_angle if e.angular else format_length
        unit = angle_unit if e.angular else length_unit
        parts.append(f"{e.axis} {fmt(e.value, unit)} (±{fmt(e.limit, unit)})")
    return ", ".join(parts)
