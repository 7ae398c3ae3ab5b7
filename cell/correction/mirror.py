"""The corrected program: every point moved against the smoothed error at its time.

Seed 002, 3.3.4: the program keeps its points, as many as before (more points would
change the robot's dynamics); each point P at the time the controller passes it becomes
P* = P − Ê(t), the smoothed error mirrored, in all six coordinates. A second run of the
corrected program, measured against the original points, corrects again the same way
(seed 5 and 6: "an iteration of the method").

The seed's correction assumes the error does not change when the program does. It does:
a corrected path engages the material differently, the cutting force changes and so does
the deflection (seed 4.2). `identify_response` estimates, from the two runs, how the error
measured against the target answers an offset u of the program, E(u) ≈ E(0) + M·u, with M
a 3×3 in the path's own frame (tangent, normal, tool axis); the seed's assumption is M = I
(the robot's own error unchanged). `newton` then takes the next offset as u ← u − M⁻¹·Ê
instead of u ← u − Ê. Positions only; orientations are mirrored as the seed does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from cell.correction.deviation import Deviation
from cell.correction.errors import CorrectionError
from cell.correction.program import Program
from cell.correction.smoothing import (
    MIN_POINTS_PER_ZONE,
    RMS_TOLERANCE_M,
    ZoneChoice,
    choose_zones,
    interpolate_raw,
)

__all__ = [
    "SmoothedError",
    "identify_response",
    "mirror",
    "newton",
    "path_frames",
    "smooth",
]

Method = Literal["zones", "raw"]


@dataclass(frozen=True)
class SmoothedError:
    """The error Ê(t) of every coordinate: zone regressions, or the raw samples interpolated."""

    method: Method
    deviation: Deviation
    zones: tuple[ZoneChoice, ...] = ()
    """Per coordinate (x, y, z, then rx, ry, rz when measured) for ``method="zones"``."""

    def __call__(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """(m, 3) or (m, 6) at program times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        coords = self.deviation.coordinates()
        if self.method == "raw":
            t_measured = self.deviation.t_s
            columns = [interpolate_raw(t_measured, c, t) for c in coords.T]
            return np.column_stack(columns)
        return np.column_stack([choice.fit(t) for choice in self.zones])

    @property
    def has_rotation(self) -> bool:
        return self.deviation.rotation_rad is not None


def smooth(
    deviation: Deviation,
    sigma_m: float,
    sigma_rad: float | None = None,
    method: Method = "zones",
    min_points: int = MIN_POINTS_PER_ZONE,
    tolerance_m: float = RMS_TOLERANCE_M,
) -> SmoothedError:
    """Ê per coordinate: the seed's zone regression (σ per position coordinate, m; per
    rotation coordinate, rad), or ``raw`` (the naive mirror without smoothing)."""
    if method == "raw":
        return SmoothedError("raw", deviation)
    if method != "zones":
        raise CorrectionError(f"unknown smoothing {method!r}; use 'zones' or 'raw'")
    coords = deviation.coordinates()
    choices = [
        choose_zones(deviation.t_s, coords[:, j], sigma_m, min_points, tolerance_m)
        for j in range(3)
    ]
    if coords.shape[1] == 6:
        if sigma_rad is None or not (math.isfinite(sigma_rad) and sigma_rad > 0.0):
            raise CorrectionError("a measured orientation needs its σ (sigma_rad > 0)")
        # The tolerance scales with σ as the seed's 0.01 mm does with its 0.05 mm.
        tol_rad = tolerance_m * sigma_rad / sigma_m
        choices += [
            choose_zones(deviation.t_s, coords[:, j], sigma_rad, min_points, tol_rad)
            for j in range(3, 6)
        ]
    return SmoothedError("zones", deviation, tuple(choices))


def mirror(executed: Program, error: SmoothedError, gain: float = 1.0) -> Program:
    """The program that ran, every point of its machining part moved by −gain·Ê at the time
    it passed it (the points outside it stay, as the seed leaves them)."""
    if not 0.0 < gain < 2.0:
        raise CorrectionError(f"the gain must be in (0, 2), got {gain}")
    e = gain * error(executed.point_times_s) * executed.cut_points[:, None]
    positions = executed.positions_m - e[:, :3]
    rotations = executed.rotations
    if error.has_rotation and rotations is not None:
        rotations = Rotation.from_rotvec(-e[:, 3:]).as_matrix() @ rotations
    return executed.with_points(positions, rotations)


def path_frames(program: Program) -> NDArray[np.float64]:
    """(n, 3, 3): columns tangent, normal, tool axis at each point (world).

    The tool axis is each point's z axis (world z without orientations), made normal to
    the tangent; the normal completes the right-handed frame.
    """
    tangent = program.tangents()
    if program.rotations is not None:
        axis = program.rotations[:, :, 2]
    else:
        axis = np.broadcast_to([0.0, 0.0, 1.0], tangent.shape)
    axis = axis - np.sum(axis * tangent, axis=1, keepdims=True) * tangent
    norms = np.linalg.norm(axis, axis=1, keepdims=True)
    if np.any(norms < 1e-6):
        raise CorrectionError("the path runs along the tool axis: its frame is undefined")
    axis = axis / norms
    normal = np.cross(axis, tangent)
    return np.stack([tangent, normal, axis], axis=2)


def identify_response(
    offsets_m: NDArray[np.float64],
    first_m: NDArray[np.float64],
    second_m: NDArray[np.float64],
    frames: NDArray[np.float64],
    ridge: float = 0.05,
) -> NDArray[np.float64]:
    """M (3×3, path frame) with E(u₁) − E(0) ≈ M·u₁, from two runs at the points.

    ``offsets_m`` is u₁ (the second program minus the first, per point), ``first_m`` and
    ``second_m`` the smoothed errors of the two runs at their points, all (n, 3) in world;
    ``frames`` the points' path frames (`path_frames`). Least squares with a ridge that
    pulls M towards the identity (the seed's assumption) where u₁ does not excite it.
    """
    n = len(offsets_m)
    if not (offsets_m.shape == first_m.shape == second_m.shape == (n, 3)):
        raise CorrectionError("offsets and both errors must be (n, 3) at the same points")
    to_path = np.transpose(frames, (0, 2, 1))
    u = np.einsum("nij,nj->ni", to_path, offsets_m)
    du = np.einsum("nij,nj->ni", to_path, second_m - first_m)  # M·u
    scale = ridge * float(np.sum(u * u)) / 3.0
    if scale <= 0.0:
        raise CorrectionError("the two programs are the same: nothing to identify from")
    gram = u.T @ u + scale * np.eye(3)
    cross = du.T @ u + scale * np.eye(3)
    return cross @ np.linalg.inv(gram)


def newton(
    executed: Program,
    target: Program,
    error: SmoothedError,
    response: NDArray[np.float64],
    frames: NDArray[np.float64],
) -> Program:
    """The next program: u ← u − M⁻¹·Ê(t_k) at each point, positions in the path frame."""
    if executed.n_points != target.n_points:
        raise CorrectionError("the program that ran and the target differ in points")
    e = error(executed.point_times_s) * executed.cut_points[:, None]
    step_path = np.linalg.solve(response, np.einsum("nji,nj->in", frames, e[:, :3])).T
    step = np.einsum("nij,nj->ni", frames, step_path)
    positions = executed.positions_m - step
    rotations = executed.rotations
    if error.has_rotation and rotations is not None:
        rotations = Rotation.from_rotvec(-e[:, 3:]).as_matrix() @ rotations
    return executed.with_points(positions, rotations)
