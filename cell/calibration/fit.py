"""Least-squares solving, observability checks and residual statistics for the calibrations."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from cell.geometry import Pose

__all__ = [
    "BALL_PRISM_RADIUS_M",
    "CalibrationError",
    "FitStatistics",
    "Solution",
    "check_points",
    "perturbed",
    "pose_from_matrix",
    "solve",
]

BALL_PRISM_RADIUS_M = 0.01905
"""The 1.5-inch ball prism: measured points are its centre, 19.05 mm off the surface (eq. 6.10)."""

RANK_TOLERANCE = 1e-8
"""Smallest singular value of the column-normalised Jacobian, relative to the largest, below
which a parameter combination counts as undetermined by the data. The central-difference
Jacobian is good to ≈ 1e-10, so an exact degeneracy lands well below it."""


class CalibrationError(ValueError):
    """Calibration data that cannot determine the unknowns; the message says what to measure."""


def check_points(points: ArrayLike, name: str, minimum: int) -> NDArray[np.float64]:
    """Return ``points`` as a finite (N, 3) array with N ≥ ``minimum``, or raise."""
    try:
        p = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name} must be numeric points of shape (N, 3)") from exc
    if p.ndim != 2 or p.shape[1] != 3:
        raise CalibrationError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise CalibrationError(f"{name} contains non-finite coordinates")
    if len(p) < minimum:
        raise CalibrationError(f"{name}: {len(p)} points given, at least {minimum} are needed")
    return p


def perturbed(base: NDArray[np.float64], delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``base`` (4×4) moved by δt and turned by Exp(δφ) about its origin, in parent axes.

    This is the minimal six-parameter form of a pose used by every fit here:
    R = Exp(δφ)·R₀ and t = t₀ + δt, with ``delta = (δt, δφ)`` in metres and radians.
    """
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(delta[3:6]).as_matrix() @ base[:3, :3]
    out[:3, 3] = base[:3, 3] + delta[:3]
    return out


def _left_jacobian(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """J_l of SO(3): Exp(φ + δ) ≈ Exp(J_l(φ)·δ)·Exp(φ) (Barfoot, State Estimation, eq. 7.77)."""
    theta = float(np.linalg.norm(rotvec))
    k: NDArray[np.float64] = np.array(
        [[0.0, -rotvec[2], rotvec[1]], [rotvec[2], 0.0, -rotvec[0]], [-rotvec[1], rotvec[0], 0.0]],
        dtype=np.float64,
    )
    if theta < 1e-6:
        return np.eye(3) + 0.5 * k
    return (
        np.eye(3)
        + (1.0 - math.cos(theta)) / theta**2 * k
        + (theta - math.sin(theta)) / theta**3 * (k @ k)
    )


@dataclass(frozen=True)
class Solution:
    """A converged least-squares fit: parameters, covariance and the fit's own noise estimate."""

    x: NDArray[np.float64]
    covariance: NDArray[np.float64]
    """Of the parameters, with rotation vectors re-expressed as left perturbations of the
    solution; scaled by the a-posteriori variance factor."""
    variance_factor: float
    """σ₀² = Σr²/(m − n) of the weighted residuals: ≈ 1 when the stated σ are right."""
    residuals: NDArray[np.float64]
    iterations: int
    names: tuple[str, ...]

    @property
    def std(self) -> dict[str, float]:
        return dict(zip(self.names, np.sqrt(np.diag(self.covariance)), strict=True))


def solve(
    residuals: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    x0: ArrayLike,
    names: Sequence[str],
    rotation_slices: Sequence[slice],
    what: str,
) -> Solution:
    """Minimise Σ residuals(x)² (Levenberg-Marquardt, central-difference Jacobian) and
    check that x is determined.

    ``rotation_slices`` name the rotation vectors in x, so the covariance can be given
    about the solution. The Jacobian is checked at the solution: if its column-normalised
    form is rank deficient, the data cannot determine some combination of parameters,
    and `CalibrationError` names it (``what`` says which calibration).
    """
    start = np.asarray(x0, dtype=float)
    equations = len(residuals(start))
    if equations < len(start):
        raise CalibrationError(
            f"{what}: {equations} equations for {len(start)} unknowns; measure more points or poses"
        )
    result = least_squares(
        residuals,
        start,
        method="lm",
        jac="3-point",
        x_scale="jac",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
    )
    if result.status <= 0 or not np.all(np.isfinite(result.x)):
        raise CalibrationError(f"{what}: the least-squares fit did not converge ({result.message})")
    jac = np.asarray(result.jac, dtype=float)
    scale = np.linalg.norm(jac, axis=0)
    if np.any(scale == 0.0):
        idle = ", ".join(n for n, s in zip(names, scale, strict=True) if s == 0.0)
        raise CalibrationError(f"{what}: the data do not depend on {idle} at all")
    _, singular, vt = np.linalg.svd(jac / scale, full_matrices=False)
    if singular[-1] < RANK_TOLERANCE * singular[0]:
        weights = np.abs(vt[-1])
        involved = ", ".join(names[i] for i in np.argsort(weights)[::-1][:4] if weights[i] > 0.1)
        raise CalibrationError(
            f"{what}: the data do not determine a combination of {involved} "
            f"(condition {singular[0] / max(singular[-1], 1e-300):.1e}); "
            "spread the poses or points more widely"
        )
    m, n = jac.shape
    variance_factor = float(result.fun @ result.fun / (m - n)) if m > n else 1.0
    scaled_inverse = (vt.T / singular**2) @ vt  # (JᵀJ)⁻¹ of the column-normalised Jacobian
    covariance = variance_factor * scaled_inverse / np.outer(scale, scale)
    transform = np.eye(n)
    for s in rotation_slices:
        transform[s, s] = _left_jacobian(result.x[s])
    covariance = transform @ covariance @ transform.T
    return Solution(
        x=result.x,
        covariance=covariance,
        variance_factor=variance_factor,
        residuals=result.fun,
        iterations=int(result.nfev),
        names=tuple(names),
    )


@dataclass(frozen=True)
class FitStatistics:
    """How well a calibration fits its data, and how well its unknowns are determined."""

    position_residuals_m: NDArray[np.float64]
    """Per pair (or point): the length of its position residual."""
    rotation_residuals_rad: NDArray[np.float64] | None
    """Per pair: the angle of its rotation residual (None for point-only data)."""
    iterations: int
    """Residual evaluations the solver used."""
    parameter_std: dict[str, float]
    """1σ of each unknown (m or rad; rotations about the parent frame's axes)."""
    covariance: NDArray[np.float64]
    variance_factor: float
    """σ₀² of the weighted residuals: ≈ 1 when the stated noise is right."""

    @property
    def rms_position_m(self) -> float:
        return float(np.sqrt(np.mean(self.position_residuals_m**2)))

    @property
    def max_position_m(self) -> float:
        return float(np.max(self.position_residuals_m))

    @property
    def rms_rotation_rad(self) -> float | None:
        r = self.rotation_residuals_rad
        return None if r is None else float(np.sqrt(np.mean(r**2)))

    @property
    def max_rotation_rad(self) -> float | None:
        r = self.rotation_residuals_rad
        return None if r is None else float(np.max(r))

    @classmethod
    def of(
        cls,
        solution: Solution,
        position_residuals_m: NDArray[np.float64],
        rotation_residuals_rad: NDArray[np.float64] | None = None,
    ) -> FitStatistics:
        return cls(
            position_residuals_m=np.asarray(position_residuals_m, dtype=float),
            rotation_residuals_rad=None
            if rotation_residuals_rad is None
            else np.asarray(rotation_residuals_rad, dtype=float),
            iterations=solution.iterations,
            parameter_std=solution.std,
            covariance=solution.covariance,
            variance_factor=solution.variance_factor,
        )


def pose_from_matrix(matrix: NDArray[np.float64]) -> Pose:
    """A `Pose` from a fitted 4×4, re-orthonormalised against rounding."""
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    m = np.eye(4)
    m[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    m[:3, 3] = matrix[:3, 3]
    return Pose.from_matrix(m)
