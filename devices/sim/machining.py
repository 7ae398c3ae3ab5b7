"""The machining process of the simulated cell: a part with stock, and the cutting force.

Seed 002 trims and surfaces composite parts: a circular part (2.2.1), the tool engaged
half its diameter (table 1: a_e = 5.25 mm with a 10 mm cutter, at Vf = 1720 mm/min), and
cutting forces of 46 N and 90 N measured in a frame tangent to the path (4: Xt across,
Yt along the feed). The force depends on the material actually removed: the seed's COM
method holds the specific energy, power over material removal rate, so the force is
proportional to the removal rate Q = a_e·a_p·v_f (2.2.1). After a correction the tool
removes a different amount of material, the force and the robot's deflection change, and
the first correction is not complete (4.2). This model reproduces that:

- `Part`: a circular part's finished edge (radius R about a centre, a laminate between two
  heights) and its stock, a ring of radial thickness a_e (seeded, varying smoothly along
  the edge) over an arc; the material left is tracked on a fine grid of the edge, so every
  force comes from the material the tool really meets, and the machined edge is the part's
  true shape afterwards.
- `MachiningProcess`: each robot tick, from the tool's true pose and velocity, the radial
  engagement (the stock ahead of the tool down to its cutting edge), the axial engagement
  (the laminate along the flutes), the force scaled from the seed's 90 N along the path
  (against the feed) and 46 N across it, and the material removed.

Across the path the force draws the tool into the wall (``draws_in``, as in up milling) or
pushes it off (down milling): the default draws it in, so that a corrected program, which
pulls the tool back, removes less material, as the seed observed ("the tool moves out of
the material ... the cutting forces decrease", 4.2). All units SI, world frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from devices.sim.seeding import rng_for

__all__ = [
    "CuttingModel",
    "Engagement",
    "MachiningProcess",
    "MachiningSpec",
    "Part",
    "PartSpec",
    "machining_spec",
]

GRID_M = 0.2e-3
"""Resolution of the edge's material map, along the edge."""
AHEAD_M = 1.0e-3
"""The engagement is read this far ahead of the tool's leading edge, clear of the grid
cells its last cuts touched."""


@dataclass(frozen=True)
class CuttingModel:
    """The cutting force at the nominal engagement and how it scales (seed 002, 4, table 1)."""

    feed_force_N: float = 90.0  # along the path, against the feed (seed 4: Yt)
    normal_force_N: float = 46.0  # across the path (seed 4: Xt)
    radial_depth_m: float = 5.25e-3  # a_e at which the forces hold (table 1, roughing)
    axial_depth_m: float = 6.0e-3  # a_p: the laminate's thickness (assumption)
    feed_mps: float = 1.72 / 60.0  # Vf = 1720 mm/min (table 1)
    tool_diameter_m: float = 0.010  # table 1
    flute_length_m: float = 0.030  # the cutting length above the tool's tip (assumption)
    draws_in: bool = True  # the normal force pulls the tool into the wall (up milling)

    def __post_init__(self) -> None:
        for name in ("radial_depth_m", "axial_depth_m", "feed_mps", "tool_diameter_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"CuttingModel.{name} must be > 0, got {getattr(self, name)}")
        for name in ("feed_force_N", "normal_force_N"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"CuttingModel.{name} must be ≥ 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class PartSpec:
    """A circular part and its stock, in world (the part's axis vertical).

    The finished edge is the circle of ``radius_m`` about ``centre_m`` (x, y) between
    ``z_top_m − thickness_m`` and ``z_top_m``. Stock of radial thickness ``stock_m``
    (± ``stock_variation_m``, 1σ, smooth along the edge and drawn with ``seed``) stands
    outside it from ``start_deg`` to ``end_deg`` (angles about the centre, from world +x).
    """

    centre_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.5
    z_top_m: float = 0.0
    thickness_m: float = 6.0e-3
    start_deg: float = -30.0
    end_deg: float = 30.0
    stock_m: float = 5.25e-3
    stock_variation_m: float = 0.1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.radius_m > 0.0 and self.thickness_m > 0.0 and self.stock_m >= 0.0):
            raise ValueError("PartSpec needs radius_m > 0, thickness_m > 0 and stock_m ≥ 0")
        if not self.end_deg > self.start_deg:
            raise ValueError(
                f"PartSpec's stock runs from start_deg to a larger end_deg, got "
                f"{self.start_deg} to {self.end_deg}"
            )


@dataclass(frozen=True)
class MachiningSpec:
    """The cell's machining process: the cutting model and the part on the fixture."""

    cutting: CuttingModel = CuttingModel()
    part: PartSpec = PartSpec()


def machining_spec(section: Mapping[str, Any], seed: int = 0) -> MachiningSpec:
    """``[sim.machining]`` of a cell description: ``[sim.machining.cutting]`` overrides
    `CuttingModel`, ``[sim.machining.part]`` `PartSpec` (its ``seed`` defaults to ``seed``)."""
    unknown = sorted(set(section) - {"cutting", "part"})
    if unknown:
        raise ValueError(
            f"[sim.machining] has {', '.join(unknown)}; it takes [sim.machining.cutting] "
            "and [sim.machining.part]"
        )
    cutting = _replace(CuttingModel(), section.get("cutting", {}), "[sim.machining.cutting]")
    part_fields = {"seed": seed, **section.get("part", {})}
    part = _replace(PartSpec(), part_fields, "[sim.machining.part]")
    return MachiningSpec(cutting, part)


def _replace(default: Any, fields: Mapping[str, Any], where: str) -> Any:
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    try:
        return dataclasses.replace(default, **values)
    except TypeError as exc:
        known = ", ".join(f.name for f in dataclasses.fields(default))
        raise ValueError(f"{where}: {exc}; known fields: {known}") from exc


class Part:
    """The part's edge as a map of how far its material reaches, radius by angle."""

    def __init__(self, spec: PartSpec) -> None:
        self.spec = spec
        R = spec.radius_m
        margin = math.radians(5.0)
        a0, a1 = math.radians(spec.start_deg) - margin, math.radians(spec.end_deg) + margin
        n = max(math.ceil((a1 - a0) * R / GRID_M), 2)
        self.angles_rad = np.linspace(a0, a1, n + 1)
        self.step_rad = float(self.angles_rad[1] - self.angles_rad[0])
        self.reach_m = np.full(n + 1, R)  # material extends to this radius
        inside = (self.angles_rad >= math.radians(spec.start_deg)) & (
            self.angles_rad <= math.radians(spec.end_deg)
        )
        self.reach_m[inside] += spec.stock_m + _smooth_variation(spec, self.angles_rad[inside])
        self.raw_m = self.reach_m.copy()
        self.centre = np.array(spec.centre_m, dtype=float)
        self.z_bottom_m = spec.z_top_m - spec.thickness_m

    def angle_of(self, xy: NDArray[np.float64]) -> float:
        """The angle of a point about the centre, within the map's turn (rad)."""
        offset = xy - self.centre
        a0 = float(self.angles_rad[0])
        return a0 + (math.atan2(offset[1], offset[0]) - a0) % (2.0 * math.pi)

    def reach_at(self, angle_rad: float) -> float:
        """How far out the material reaches at ``angle_rad`` (the finished radius outside
        the map)."""
        i = (angle_rad - self.angles_rad[0]) / self.step_rad
        if i < 0.0 or i > len(self.angles_rad) - 1:
            return self.spec.radius_m
        k = min(int(i), len(self.angles_rad) - 2)
        f = i - k
        return float((1.0 - f) * self.reach_m[k] + f * self.reach_m[k + 1])

    def cut(self, axis_xy: NDArray[np.float64], tool_radius_m: float) -> float:
        """Remove the material inside the tool's circle; return the area removed (m²)."""
        offset = axis_xy - self.centre
        r_axis = float(np.hypot(offset[0], offset[1]))
        angle = self.angle_of(axis_xy)
        half = tool_radius_m / max(r_axis, 1e-9)
        lo = int(np.searchsorted(self.angles_rad, angle - half))
        hi = int(np.searchsorted(self.angles_rad, angle + half, side="right"))
        if hi <= lo:
            return 0.0
        x = (self.angles_rad[lo:hi] - angle) * r_axis
        inner = r_axis - np.sqrt(np.maximum(tool_radius_m**2 - x * x, 0.0))
        before = self.reach_m[lo:hi]
        after = np.minimum(before, inner)
        self.reach_m[lo:hi] = after
        return float(np.sum(before - after) * self.step_rad * self.spec.radius_m)

    def shape_error_m(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(angles, reach − radius) over the stock's arc: what the machined edge kept (> 0)
        or cut too deep (< 0), as a scanner would measure it (seed 4.3)."""
        spec = self.spec
        inside = (self.angles_rad >= math.radians(spec.start_deg)) & (
            self.angles_rad <= math.radians(spec.end_deg)
        )
        return self.angles_rad[inside], self.reach_m[inside] - spec.radius_m


def _smooth_variation(spec: PartSpec, angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """A smooth seeded variation of the stock along the edge: three waves, 1σ overall."""
    if spec.stock_variation_m == 0.0:
        return np.zeros_like(angles)
    rng = rng_for(spec.seed, "machining", "stock")
    span = math.radians(spec.end_deg - spec.start_deg)
    u = (angles - math.radians(spec.start_deg)) / span
    waves = np.zeros_like(angles)
    for cycles in (0.7, 1.6, 3.1):
        waves += rng.normal() * np.sin(2 * math.pi * cycles * u + rng.uniform(0, 2 * math.pi))
    return spec.stock_variation_m * waves * math.sqrt(2.0 / 3.0)


@dataclass(frozen=True)
class Engagement:
    """What the tool cut in one tick: radial and axial depth (m), feed (m/s), force (N)."""

    radial_m: float
    axial_m: float
    feed_mps: float
    force_N: NDArray[np.float64]
    removed_m3: float


NO_CUT = Engagement(0.0, 0.0, 0.0, np.zeros(3), 0.0)


class MachiningProcess:
    """The tool in the part: engagement, force and material removal, one robot tick at a time."""

    def __init__(self, spec: MachiningSpec) -> None:
        self.spec = spec
        self.part = Part(spec.part)
        self.last = NO_CUT
        self.removed_m3 = 0.0

    def step(
        self,
        T_world_tcp: NDArray[np.float64],
        velocity_mps: NDArray[np.float64],
        spindle_on: bool,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The force on the tool (N, world) and the point it acts at, for the tool's true
        pose (the TCP at the tool's tip, z along the tool axis out of the spindle) and the
        feed velocity the robot drives it at; the material in the tool's path is removed."""
        cutting, part = self.spec.cutting, self.part
        tip, axis = T_world_tcp[:3, 3], T_world_tcp[:3, 2]
        if axis[2] > -math.cos(math.radians(20.0)):
            self.last = NO_CUT  # the model holds for a tool pointing down, within 20°
            return np.zeros(3), tip
        top = tip[2] - cutting.flute_length_m * axis[2]  # the flutes reach up to here
        axial = min(part.spec.z_top_m, top) - max(part.z_bottom_m, tip[2])
        if axial <= 0.0:
            self.last = NO_CUT
            return np.zeros(3), tip
        z_mid = 0.5 * (min(part.spec.z_top_m, top) + max(part.z_bottom_m, tip[2]))
        at = tip + axis * (z_mid - tip[2]) / axis[2]  # on the tool axis, mid-engagement
        offset = at[:2] - part.centre
        r_axis = float(np.hypot(offset[0], offset[1]))
        radial_dir = np.array([offset[0], offset[1], 0.0]) / max(r_axis, 1e-9)
        tangent = np.array([-radial_dir[1], radial_dir[0], 0.0])
        feed = float(velocity_mps @ tangent)
        direction = 1.0 if feed >= 0.0 else -1.0
        r_tool = 0.5 * cutting.tool_diameter_m
        angle = part.angle_of(at[:2])
        # The material the cutting edge meets next: just ahead of what it has cut so far.
        lead = r_tool + AHEAD_M
        ahead = part.reach_at(angle + direction * lead / max(r_axis, 1e-9))
        radial = min(max(ahead - (r_axis - r_tool), 0.0), 2.0 * r_tool)
        area = part.cut(at[:2], r_tool)
        removed = area * axial
        self.removed_m3 += removed
        if radial == 0.0 or not spindle_on:
            self.last = Engagement(radial, axial, abs(feed), np.zeros(3), removed)
            return np.zeros(3), at
        # Force ∝ removal rate Q = a_e·a_p·v_f (the seed's constant specific energy).
        scale = (radial * axial * abs(feed)) / (
            cutting.radial_depth_m * cutting.axial_depth_m * cutting.feed_mps
        )
        scale = min(scale, 4.0)
        into_wall = -radial_dir  # the material is inside the finished edge's ring of stock
        normal = into_wall if cutting.draws_in else -into_wall
        force = scale * (
            -direction * cutting.feed_force_N * tangent + cutting.normal_force_N * normal
        )
        self.last = Engagement(radial, axial, abs(feed), force, removed)
        return force, at
