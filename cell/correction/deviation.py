"""The robot's error at every measured point (seed 002, 3.3.2).

The error vector is taken at the same time, not normal to the path: the measured point P
at time t is compared with the desired point at t (seed fig. 6). Here E = measured −
desired, the robot's error; the seed's eq. 1 writes the deviation D = Pi − Pm = −E, and
its corrected point P* = Pi + D = Pi − E (eq. 2). Rotations: E_rot is the rotation vector
of R_measured · R_desiredᵀ, in world (rad).

The desired path is the target program's polyline timed as the program that ran: on a
first run the two are the same; after a correction the robot ran the corrected points with
their own timing, and the error is still measured against the original points at the same
fraction of the same segment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.correction.errors import CorrectionError
from cell.correction.program import Program

__all__ = ["Deviation", "deviation"]


@dataclass(frozen=True)
class Deviation:
    """E at each measured point within the motion: program time (s), position (m), rotation."""

    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    rotation_rad: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        return len(self.t_s)

    def coordinates(self) -> NDArray[np.float64]:
        """(n, 3) or (n, 6): x, y, z (m), then rx, ry, rz (rad) when measured."""
        if self.rotation_rad is None:
            return self.position_m
        return np.hstack([self.position_m, self.rotation_rad])


def deviation(
    t_s: NDArray[np.float64],
    positions_m: NDArray[np.float64],
    executed: Program,
    t0_s: float,
    target: Program | None = None,
    rotations: NDArray[np.float64] | None = None,
) -> Deviation:
    """E = measured − desired for the samples taken while the program moved (within its
    machining part, `Program.cut`, when it has one).

    ``t_s`` and ``positions_m`` (and ``rotations``, (n, 3, 3), of the same point) are the
    measurement in its clock; ``t0_s`` its time of the program's start (`cell.correction.
    sync`). ``target`` is the path wanted (default: ``executed`` itself).
    """
    target = executed if target is None else target
    if target.n_points != executed.n_points:
        raise CorrectionError(
            f"the target has {target.n_points} points and the program that ran "
            f"{executed.n_points}: a corrected program keeps the number of points"
        )
    t = np.asarray(t_s, dtype=float) - t0_s
    start, end = executed.cut_times_s
    inside = (t >= start) & (t <= end)
    if inside.sum() < 2:
        raise CorrectionError(
            f"only {int(inside.sum())} measured samples fall within the program's "
            f"{end - start:.2f} s of motion (machining part); check the synchronisation"
        )
    tau = t[inside]
    k, f = executed.segment_at(tau)
    error_p = np.asarray(positions_m, dtype=float)[inside] - target.position_at_segment(k, f)
    error_r = None
    if rotations is not None:
        R_meas = np.asarray(rotations, dtype=float)[inside]
        R_des = target.rotation_at_segment(k, f)
        error_r = Rotation.from_matrix(R_meas @ np.transpose(R_des, (0, 2, 1))).as_rotvec()
    return Deviation(tau, error_p, error_r)
