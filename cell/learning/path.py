"""The seed's training path: a polygon circumscribed about a circle (seed 004 sec. 4.1).

"Circumscribed polygon is made outside the ideal circle, and the distance between the
vertex of the polygon and the ideal circle is 0.1 mm. The vertexes of the polygon are the
initial instruction positions." A polygon of n sides circumscribed about a circle of
radius r has its vertices at r / cos(π/n), so n is the least that keeps r·(1/cos(π/n) − 1)
within the gap.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["circumscribed_polygon", "sides_for_gap"]


def sides_for_gap(radius_m: float, gap_m: float) -> int:
    """The fewest sides whose vertices lie within ``gap_m`` outside the circle."""
    if not (radius_m > 0.0 and gap_m > 0.0):
        raise ValueError(f"radius and gap must be > 0 m, got {radius_m}, {gap_m}")
    return max(3, math.ceil(math.pi / math.acos(radius_m / (radius_m + gap_m))))


def circumscribed_polygon(
    center_m: ArrayLike,
    radius_m: float,
    gap_m: float = 1e-4,
    normal: ArrayLike = (0.0, 0.0, 1.0),
) -> NDArray[np.float64]:
    """Vertices (n, 3) of the polygon about the circle, counter-clockwise about ``normal``.

    The first vertex lies along the plane's first axis (x, unless the normal is x).
    """
    c = np.asarray(center_m, dtype=float)
    n = np.asarray(normal, dtype=float)
    if c.shape != (3,) or n.shape != (3,) or not np.linalg.norm(n) > 0.0:
        raise ValueError(f"need a centre (3,) in m and a non-zero normal (3,), got {c}, {n}")
    n = n / np.linalg.norm(n)
    seed = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = seed - (seed @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    sides = sides_for_gap(radius_m, gap_m)
    vertex_radius = radius_m / math.cos(math.pi / sides)
    angles = 2.0 * math.pi * np.arange(sides) / sides
    return c + vertex_radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
