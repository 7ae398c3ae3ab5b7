"""Continuous tool paths: lines and arcs joined end to end, with the tool's orientation along them.

A `ToolPath` is what a path task commands and what the robot's interpolator follows: the
pose of a tool point (the TCP) as a function of arc length s (m) along the path. Segments
are `Line` and `Arc` (a circle is an arc of 2π or more); the orientation is slerped between
the rotations given at the segment ends, so a list of poses is a polyline whose orientation
turns smoothly from one pose to the next. Corners where the tangent turns are points the
tool must stop at (a fine point) unless the path blends them (`ToolPath.polyline` with a
``zone_m``, a circular fillet as a controller's zone).

Pure geometry in SI units: no clocks, no I/O. The frame is whatever the caller's is (world
for a task, the robot base for the interpolator).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

__all__ = [
    "JOIN_TOLERANCE_M",
    "Arc",
    "Line",
    "Segment",
    "ToolPath",
    "circle_in_plane",
]

JOIN_TOLERANCE_M = 1e-6
"""Consecutive segments must meet within this distance."""
TANGENT_TOLERANCE_RAD = 1e-3
"""A joint whose tangents differ by less is smooth; above it is a corner (stop there)."""


def _vector(value: ArrayLike, name: str) -> NDArray[np.float64]:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector in m, got {value!r}")
    return v


@dataclass(frozen=True)
class Line:
    """A straight segment from ``start`` to ``end`` (m)."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector(self.start, "line start"))
        object.__setattr__(self, "end", _vector(self.end, "line end"))
        if self.length_m <= 0.0:
            raise ValueError(f"a line needs two distinct points, got {self.start.tolist()} twice")

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    def position(self, u: float) -> NDArray[np.float64]:
        return self.start + (u / self.length_m) * (self.end - self.start)

    def tangent(self, u: float) -> NDArray[np.float64]:
        return (self.end - self.start) / self.length_m

    def curvature(self, u: float) -> float:
        return 0.0


@dataclass(frozen=True)
class Arc:
    """An arc about ``centre`` from ``start``, turning ``sweep_rad`` about ``normal``.

    The sweep is signed (right hand about the normal); |sweep| > 2π makes several turns.
    ``start − centre`` must be perpendicular to the normal; its length is the radius.
    """

    centre: NDArray[np.float64]
    start: NDArray[np.float64]
    normal: NDArray[np.float64]
    sweep_rad: float

    def __post_init__(self) -> None:
        centre = _vector(self.centre, "arc centre")
        start = _vector(self.start, "arc start")
        normal = _vector(self.normal, "arc normal")
        n = float(np.linalg.norm(normal))
        if n < 1e-12:
            raise ValueError("an arc's normal must not be zero")
        normal = normal / n
        radial = start - centre
        radius = float(np.linalg.norm(radial))
        if radius <= 0.0:
            raise ValueError("an arc's start must differ from its centre")
        if abs(float(radial @ normal)) > 1e-6 * max(radius, 1.0):
            raise ValueError(
                f"arc start {start.tolist()} is not in the plane through the centre normal to "
                f"{normal.tolist()}"
            )
        if not (math.isfinite(self.sweep_rad) and self.sweep_rad != 0.0):
            raise ValueError(f"an arc's sweep must be a non-zero angle, got {self.sweep_rad}")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "sweep_rad", float(self.sweep_rad))
        object.__setattr__(self, "_e1", radial / radius)
        object.__setattr__(self, "_e2", np.cross(normal, radial / radius))
        object.__setattr__(self, "_radius", radius)

    @classmethod
    def through(cls, start: ArrayLike, via: ArrayLike, end: ArrayLike) -> Arc:
        """The arc from ``start`` through ``via`` to ``end`` (RAPID MoveC's circle point)."""
        a, b, c = _vector(start, "arc start"), _vector(via, "arc via"), _vector(end, "arc end")
        ab, ac = b - a, c - a
        normal = np.cross(ab, ac)
        area2 = float(normal @ normal)
        if area2 < 1e-18:
            raise ValueError(f"arc points {a.tolist()}, {b.tolist()}, {c.tolist()} are on one line")
        # Circumcentre: a + (|ac|²·(ab×ac)×ab + |ab|²·ac×(ab×ac)) / (2|ab×ac|²).
        centre = a + (
            float(ac @ ac) * np.cross(normal, ab) + float(ab @ ab) * np.cross(ac, normal)
        ) / (2.0 * area2)
        unit = normal / math.sqrt(area2)
        e1 = (a - centre) / np.linalg.norm(a - centre)
        e2 = np.cross(unit, e1)

        def angle(p: NDArray[np.float64]) -> float:
            r = p - centre
            return math.atan2(float(r @ e2), float(r @ e1)) % (2.0 * math.pi)

        # With the normal ab×ac the three points run counter-clockwise: via comes before end.
        return cls(centre, a, unit, angle(c))

    @property
    def radius_m(self) -> float:
        return float(self._radius)  # type: ignore[attr-defined]

    @property
    def length_m(self) -> float:
        return self.radius_m * abs(self.sweep_rad)

    def _angle(self, u: float) -> float:
        phi = u / self.radius_m
        return phi if self.sweep_rad > 0.0 else -phi

    def position(self, u: float) -> NDArray[np.float64]:
        phi = self._angle(u)
        e1, e2 = self._e1, self._e2  # type: ignore[attr-defined]
        return self.centre + self.radius_m * (math.cos(phi) * e1 + math.sin(phi) * e2)

    def tangent(self, u: float) -> NDArray[np.float64]:
        phi = self._angle(u)
        e1, e2 = self._e1, self._e2  # type: ignore[attr-defined]
        t = -math.sin(phi) * e1 + math.cos(phi) * e2
        return t if self.sweep_rad > 0.0 else -t

    def curvature(self, u: float) -> float:
        return 1.0 / self.radius_m

    @property
    def end(self) -> NDArray[np.float64]:
        return self.position(self.length_m)


Segment = Line | Arc


class ToolPath:
    """Segments joined end to end and the tool's rotation at each segment end.

    ``rotations`` holds len(segments) + 1 rotation matrices (3×3): the orientation at the
    start of each segment and at the end of the last. Within a segment the orientation is
    slerped by arc length.
    """

    def __init__(self, segments: Sequence[Segment], rotations: ArrayLike) -> None:
        if not segments:
            raise ValueError("a path needs at least one segment")
        R = np.asarray(rotations, dtype=float)
        if R.shape != (len(segments) + 1, 3, 3):
            raise ValueError(
                f"a path of {len(segments)} segments needs {len(segments) + 1} rotations, got "
                f"an array of shape {R.shape}"
            )
        for i in range(1, len(segments)):
            gap = float(np.linalg.norm(_end(segments[i - 1]) - segments[i].start))
            if gap > JOIN_TOLERANCE_M:
                raise ValueError(
                    f"path segment {i + 1} starts {gap * 1e3:.3f} mm from where segment {i} ends"
                )
        self.segments: tuple[Segment, ...] = tuple(segments)
        self.rotations = Rotation.from_matrix(R)
        lengths = [s.length_m for s in self.segments]
        self._starts = [0.0, *np.cumsum(lengths).tolist()]
        self.length_m = float(self._starts[-1])
        self._slerps = [
            Slerp([0.0, lengths[i]], self.rotations[i : i + 2]) for i in range(len(lengths))
        ]
        self._constant = bool(
            np.all((self.rotations[1:] * self.rotations[0].inv()).magnitude() < 1e-12)
        )
        self._R0 = self.rotations[0].as_matrix()

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def constant(cls, segments: Sequence[Segment], rotation: ArrayLike) -> ToolPath:
        """Segments with one tool orientation throughout (3×3 rotation matrix)."""
        R = np.asarray(rotation, dtype=float)
        return cls(segments, np.repeat(R[None], len(segments) + 1, axis=0))

    @classmethod
    def polyline(cls, poses: Sequence[NDArray[np.float64]], zone_m: float = 0.0) -> ToolPath:
        """Straight lines through the poses (4×4), orientation slerped from pose to pose.

        ``zone_m`` > 0 blends each corner with a circular fillet that leaves the lines that
        far before the corner (a controller's zone), so the tool need not stop there; the
        orientation then changes at the corner's fillet as on the lines around it.
        """
        if len(poses) < 2:
            raise ValueError(f"a polyline needs at least two poses, got {len(poses)}")
        if not (math.isfinite(zone_m) and zone_m >= 0.0):
            raise ValueError(f"zone_m must be ≥ 0, got {zone_m}")
        points = [np.asarray(p, dtype=float)[:3, 3] for p in poses]
        rotations = [np.asarray(p, dtype=float)[:3, :3] for p in poses]
        for i in range(1, len(points)):
            if np.linalg.norm(points[i] - points[i - 1]) <= 0.0:
                raise ValueError(f"polyline poses {i} and {i + 1} are at the same point")
        if zone_m == 0.0 or len(points) == 2:
            lines = [Line(points[i], points[i + 1]) for i in range(len(points) - 1)]
            return cls(lines, rotations)
        segments: list[Segment] = []
        seg_rotations: list[NDArray[np.float64]] = [rotations[0]]
        current = points[0]
        for i in range(1, len(points) - 1):
            before, corner, after = points[i - 1], points[i], points[i + 1]
            d1 = (corner - before) / np.linalg.norm(corner - before)
            d2 = (after - corner) / np.linalg.norm(after - corner)
            turn = math.acos(max(-1.0, min(1.0, float(d1 @ d2))))
            limit = 0.5 * min(
                float(np.linalg.norm(corner - before)), float(np.linalg.norm(after - corner))
            )
            zone = min(zone_m, limit)
            if turn < TANGENT_TOLERANCE_RAD or turn > math.pi - 1e-6 or zone <= 0.0:
                segments.append(Line(current, corner))
                seg_rotations.append(rotations[i])
                current = corner
                continue
            entry, leave = corner - zone * d1, corner + zone * d2
            if np.linalg.norm(entry - current) > JOIN_TOLERANCE_M:
                segments.append(Line(current, entry))
                seg_rotations.append(rotations[i])
            radius = zone / math.tan(0.5 * turn)
            # The fillet's centre lies normal to the incoming line, on the side it turns to.
            inward = d2 - float(d1 @ d2) * d1
            centre = entry + radius * (inward / np.linalg.norm(inward))
            normal = np.cross(d1, d2)
            segments.append(Arc(centre, entry, normal, turn))
            seg_rotations.append(rotations[i])
            current = leave
        segments.append(Line(current, points[-1]))
        seg_rotations.append(rotations[-1])
        return cls(segments, seg_rotations)

    # -- evaluation ---------------------------------------------------------------------
    def _locate(self, s: float) -> tuple[int, float]:
        s = min(max(s, 0.0), self.length_m)
        i = min(bisect.bisect_right(self._starts, s) - 1, len(self.segments) - 1)
        return i, s - self._starts[i]

    def position(self, s: float) -> NDArray[np.float64]:
        """The tool point at arc length ``s`` (clamped to the path)."""
        i, u = self._locate(s)
        return self.segments[i].position(u)

    def tangent(self, s: float) -> NDArray[np.float64]:
        i, u = self._locate(s)
        return self.segments[i].tangent(u)

    def curvature(self, s: float) -> float:
        i, u = self._locate(s)
        return self.segments[i].curvature(u)

    def rotation_matrix(self, s: float) -> NDArray[np.float64]:
        if self._constant:
            return self._R0
        i, u = self._locate(s)
        return self._slerps[i](u).as_matrix()

    def pose(self, s: float) -> NDArray[np.float64]:
        """T_frame_tool at arc length ``s`` as a 4×4 array (a new array)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation_matrix(s)
        T[:3, 3] = self.position(s)
        return T

    @property
    def start_pose(self) -> NDArray[np.float64]:
        return self.pose(0.0)

    @property
    def end_pose(self) -> NDArray[np.float64]:
        return self.pose(self.length_m)

    def corners(self) -> list[float]:
        """Arc lengths of the joints where the tangent turns (the tool stops there)."""
        found = []
        for i in range(1, len(self.segments)):
            before = self.segments[i - 1]
            t1, t2 = before.tangent(before.length_m), self.segments[i].tangent(0.0)
            if math.acos(max(-1.0, min(1.0, float(t1 @ t2)))) > TANGENT_TOLERANCE_RAD:
                found.append(self._starts[i])
        return found

    def rotation_rate(self, s: float) -> float:
        """How fast the orientation turns with arc length here, rad per m."""
        if self._constant:
            return 0.0
        i, _ = self._locate(s)
        length = self.segments[i].length_m
        angle = float((self.rotations[i + 1] * self.rotations[i].inv()).magnitude())
        return angle / length

    def transformed(self, T: ArrayLike) -> ToolPath:
        """The same path expressed in another frame: T · pose(s) for every s (T is 4×4)."""
        M = np.asarray(T, dtype=float)
        R, p = M[:3, :3], M[:3, 3]
        segments: list[Segment] = []
        for seg in self.segments:
            if isinstance(seg, Line):
                segments.append(Line(R @ seg.start + p, R @ seg.end + p))
            else:
                segments.append(
                    Arc(R @ seg.centre + p, R @ seg.start + p, R @ seg.normal, seg.sweep_rad)
                )
        return ToolPath(segments, R @ self.rotations.as_matrix())


def _end(segment: Segment) -> NDArray[np.float64]:
    return segment.end if isinstance(segment, Line) else segment.position(segment.length_m)


def circle_in_plane(
    centre: ArrayLike,
    radius_m: float,
    normal: ArrayLike,
    start_direction: ArrayLike,
    sweep_rad: float,
) -> Arc:
    """A circle (or arc) of ``radius_m`` about ``centre`` in the plane normal to ``normal``,
    starting in ``start_direction`` (projected into the plane), turning ``sweep_rad`` (signed
    about the normal: positive is counter-clockwise seen from the normal's tip)."""
    c = _vector(centre, "circle centre")
    n = _vector(normal, "circle normal")
    n = n / np.linalg.norm(n)
    d = _vector(start_direction, "circle start direction")
    d = d - float(d @ n) * n
    if np.linalg.norm(d) < 1e-9:
        raise ValueError("the circle's start direction must not be along its normal")
    if not radius_m > 0.0:
        raise ValueError(f"a circle's radius must be positive, got {radius_m}")
    return Arc(c, c + radius_m * d / np.linalg.norm(d), n, sweep_rad)
