"""A tool path as the controller runs it: points of the controlled point, a feed, a time law.

Seed 002, 3.3.1: the NC program is a succession of points with their orientation and the
feed; the desired path between two points is the straight line the controller
interpolates (G1), so the desired pose at any time follows from the points and the feed.
The seed interpolates at the feed speed alone. A controller also ramps the speed up and
down at the ends of the path; `Program` models that with ``accel_mps2`` (one trapezoid
over the whole length, through every point at the feed, as a continuous-path MoveL with
zones runs), and None gives the seed's constant feed. All lengths m, times s, rotations as
3×3 matrices in world; time 0 is the start of the motion (the end of the pause).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = ["Program"]


@dataclass(frozen=True)
class Program:
    """The program's points in order, the feed speed and how the controller ramps it.

    ``positions_m`` is (n, 3), ``rotations`` (n, 3, 3) or None for a constant orientation
    taken as identity. At least two points, and no two consecutive points at the same place.
    ``cut`` is the machining part, the first and last point in the material (0-based,
    inclusive): seed 4 corrects only that part, "the robot's deviations observed when the
    tool is out of the material ... not taken into account and uncorrected". None: all.
    """

    positions_m: NDArray[np.float64]
    speed_mps: float
    accel_mps2: float | None = None
    rotations: NDArray[np.float64] | None = None
    cut: tuple[int, int] | None = None
    _arc: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = np.array(self.positions_m, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2 or not np.all(np.isfinite(p)):
            raise ValueError(f"a program needs (n ≥ 2, 3) finite positions, got {p.shape}")
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        if np.any(steps <= 1e-9):
            k = int(np.argmin(steps))
            raise ValueError(f"program points {k} and {k + 1} are at the same place")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise ValueError(f"the feed must be a positive speed, got {self.speed_mps}")
        if self.accel_mps2 is not None and not (
            math.isfinite(self.accel_mps2) and self.accel_mps2 > 0.0
        ):
            raise ValueError(f"accel_mps2 must be positive or None, got {self.accel_mps2}")
        R = None
        if self.rotations is not None:
            R = np.array(self.rotations, dtype=float)
            if R.shape != (p.shape[0], 3, 3):
                raise ValueError(f"rotations must be ({p.shape[0]}, 3, 3), got {R.shape}")
        if self.cut is not None:
            first, last = self.cut
            if not 0 <= first < last < p.shape[0]:
                raise ValueError(
                    f"the machining part runs from point {first} to point {last}: it needs "
                    f"0 ≤ first < last < {p.shape[0]}"
                )
        object.__setattr__(self, "positions_m", p)
        object.__setattr__(self, "rotations", R)
        object.__setattr__(self, "_arc", np.concatenate([[0.0], np.cumsum(steps)]))

    @classmethod
    def from_points(
        cls,
        positions_m: ArrayLike,
        speed_mps: float,
        accel_mps2: float | None = None,
        quats_wxyz: ArrayLike | None = None,
        cut: tuple[int, int] | None = None,
    ) -> Program:
        """A program from positions and optional scalar-first quaternions."""
        rotations = None
        if quats_wxyz is not None:
            rotations = Rotation.from_quat(np.asarray(quats_wxyz), scalar_first=True).as_matrix()
        return cls(np.asarray(positions_m, dtype=float), speed_mps, accel_mps2, rotations, cut)

    def with_points(
        self, positions_m: NDArray[np.float64], rotations: NDArray[np.float64] | None
    ) -> Program:
        """The same feed, time law and machining part through other points (corrected)."""
        return Program(positions_m, self.speed_mps, self.accel_mps2, rotations, self.cut)

    @property
    def cut_points(self) -> NDArray[np.bool_]:
        """Which points belong to the machining part."""
        inside = np.zeros(self.n_points, dtype=bool)
        first, last = self.cut if self.cut is not None else (0, self.n_points - 1)
        inside[first : last + 1] = True
        return inside

    @property
    def cut_times_s(self) -> tuple[float, float]:
        """When the machining part begins and ends (0 and the duration without ``cut``)."""
        if self.cut is None:
            return 0.0, self.duration_s
        times = self.point_times_s
        return float(times[self.cut[0]]), float(times[self.cut[1]])

    # -- the time law ---------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def length_m(self) -> float:
        return float(self._arc[-1])

    @property
    def arc_m(self) -> NDArray[np.float64]:
        """Arc length from the first point to each point."""
        return self._arc.copy()

    @cached_property
    def _ramp(self) -> tuple[float, float, float]:
        """(v_peak, t_ramp, s_ramp) of the trapezoid (a triangle on a short path)."""
        v, a, length = self.speed_mps, self.accel_mps2, self.length_m
        if a is None:
            return v, 0.0, 0.0
        if v * v / a >= length:  # never reaches the feed
            v = math.sqrt(a * length)
        return v, v / a, 0.5 * v * v / a

    @property
    def duration_s(self) -> float:
        v, t_ramp, s_ramp = self._ramp
        return 2.0 * t_ramp + (self.length_m - 2.0 * s_ramp) / v

    def arc_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Arc length s(t) reached at times ``t_s``: 0 before the start, the length after."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        v, t_ramp, s_ramp = self._ramp
        if t_ramp == 0.0:
            return t * v
        a = v / t_ramp
        t_end = self.duration_s
        cruise = s_ramp + v * (t - t_ramp)
        s = np.where(t < t_ramp, 0.5 * a * t * t, cruise)
        return np.where(t > t_end - t_ramp, self.length_m - 0.5 * a * (t_end - t) ** 2, s)

    def time_at_arc(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """The inverse of `arc_at`: when the path reaches arc length ``s_m``."""
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        v, t_ramp, s_ramp = self._ramp
        if t_ramp == 0.0:
            return s / v
        a = v / t_ramp
        t_end = self.duration_s
        t = np.where(s < s_ramp, np.sqrt(2.0 * s / a), t_ramp + (s - s_ramp) / v)
        tail = np.sqrt(np.maximum(2.0 * (self.length_m - s) / a, 0.0))
        return np.where(s > self.length_m - s_ramp, t_end - tail, t)

    @property
    def point_times_s(self) -> NDArray[np.float64]:
        """When the controller passes each point."""
        return self.time_at_arc(self._arc)

    # -- where the path is -----------------------------------------------------------------
    def segment_at(self, t_s: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Segment index k (from point k to k+1) and the fraction along it at times ``t_s``."""
        s = self.arc_at(t_s)
        k = np.clip(np.searchsorted(self._arc, s, side="right") - 1, 0, self.n_points - 2)
        f = (s - self._arc[k]) / (self._arc[k + 1] - self._arc[k])
        return k, np.clip(f, 0.0, 1.0)

    def position_at_segment(
        self, k: NDArray[np.int64], f: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        p = self.positions_m
        return p[k] + f[:, None] * (p[k + 1] - p[k])

    def rotation_at_segment(
        self, k: NDArray[np.int64], f: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Orientation slerped along each segment (thesis eq. 3.21, as MoveL does)."""
        if self.rotations is None:
            return np.broadcast_to(np.eye(3), (len(k), 3, 3)).copy()
        R0, R1 = self.rotations[k], self.rotations[k + 1]
        turn = Rotation.from_matrix(np.transpose(R0, (0, 2, 1)) @ R1).as_rotvec()
        return R0 @ Rotation.from_rotvec(f[:, None] * turn).as_matrix()

    def positions_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """The desired position at times ``t_s`` (seed 3.3.1's reconstructed CAM_p)."""
        k, f = self.segment_at(np.atleast_1d(t_s))
        return self.position_at_segment(k, f)

    def rotations_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        k, f = self.segment_at(np.atleast_1d(t_s))
        return self.rotation_at_segment(k, f)

    def velocities_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """The desired velocity (m/s) at times ``t_s``: speed along the current segment."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        k, _ = self.segment_at(t)
        direction = self.positions_m[k + 1] - self.positions_m[k]
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        v, t_ramp, _ = self._ramp
        end = self.duration_s
        speed = np.full(t.shape, v)
        if t_ramp > 0.0:
            a = v / t_ramp
            speed = np.minimum(speed, np.minimum(a * np.maximum(t, 0.0), a * (end - t)))
        speed = np.where((t <= 0.0) | (t >= end), 0.0, np.maximum(speed, 0.0))
        return direction * speed[:, None]

    def tangents(self) -> NDArray[np.float64]:
        """Unit direction of travel at each point (the mean of its two segments)."""
        d = np.diff(self.positions_m, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t = np.vstack([d[:1], d[:-1] + d[1:], d[-1:]])
        return t / np.linalg.norm(t, axis=1, keepdims=True)
