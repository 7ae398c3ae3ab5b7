"""Co-optimisation of T_world_base and T_flange_reflector from robot/tracker pairs (thesis 6.1.1).

Every pair i holds what the robot reports, T_base_flange_i, and what the tracker
measures at the same moment: the reflector's pose T_world_reflector_i (LTD800, 6DOF)
or only its position p_world_reflector_i (FARO ION or a ball prism, 3DOF). Both
unknowns are fixed, so thesis eq. 6.1 holds for every pair:

    T_world_base · T_base_flange_i · T_flange_reflector = T_world_reflector_i

The thesis minimises Σ‖·‖ of the matrix difference (eq. 6.5) over Euler angles (6.6)
with fmincon. Here the same equations are solved as weighted least squares over a
minimal parametrisation (a translation and a rotation vector per unknown), with the
position residual divided by the tracker's coordinate σ and the rotation residual by
its angular σ, so the cost is a χ² in consistent units; its minimum is the
maximum-likelihood estimate under white noise and gives a parameter covariance.

Observability: thesis 6.1.1 says two pairs determine all twelve unknowns. They do
not: eliminating T_flange_reflector from two pairs leaves the hand-eye equation
A·X = X·B for one relative motion, which leaves the rotation about, and the
translation along, that motion's screw axis free (Shiu & Ahmad 1989). At least
three distinct pairs are needed, with relative rotations about two non-parallel
axes; both are checked, and the Jacobian at the solution is checked for rank.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from cell.calibration.fit import (
    CalibrationError,
    FitStatistics,
    check_points,
    perturbed,
    pose_from_matrix,
    solve,
)
from cell.calibration.rigid_fit import kabsch
from cell.geometry import Pose, mean_pose

__all__ = [
    "DEFAULT_SIGMA_POSITION_M",
    "DEFAULT_SIGMA_ROTATION_RAD",
    "CoOptimisation",
    "PositionCoOptimisation",
    "closed_form",
    "co_optimise",
    "co_optimise_positions",
]

DEFAULT_SIGMA_POSITION_M = 20e-6
"""LTD800 static coordinate accuracy, ±10 ppm 2σ (thesis table 5.5), at 4 m: σ = 20 µm."""

DEFAULT_SIGMA_ROTATION_RAD = math.radians(0.01)
"""LTD800 orientation accuracy ±0.02° 2σ (thesis table 5.5): σ = 0.01° per axis."""

DISTINCT_POSITION_M = 1e-4
DISTINCT_ROTATION_RAD = 1e-4
"""Two reported flange poses closer than this in both position and angle count as one."""

MIN_ROTATION_SPREAD_RAD = math.radians(0.5)
"""RMS spread of the flange rotations about their second principal axis below which the
set counts as rotating about one axis only."""

_POSE_NAMES = ("x", "y", "z", "rx", "ry", "rz")


def _stack(poses: Sequence[Pose], name: str) -> NDArray[np.float64]:
    if not all(isinstance(p, Pose) for p in poses):
        raise CalibrationError(f"{name} must be a sequence of cell.geometry.Pose")
    return np.stack([p.matrix for p in poses]) if poses else np.zeros((0, 4, 4))


def _inverse(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a stack of rigid 4×4 transforms."""
    out = np.zeros_like(m)
    rt = np.transpose(m[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", rt, m[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def _check_flange_poses(flange: NDArray[np.float64], minimum: int, what: str) -> None:
    """At least ``minimum`` distinct reported poses whose rotations span two axes."""
    kept = flange[:0]
    for m in flange:
        cos = (np.einsum("ij,nij->n", m[:3, :3], kept[:, :3, :3]) - 1.0) / 2.0  # trace(R·Rₖᵀ)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        distance = np.linalg.norm(kept[:, :3, 3] - m[:3, 3], axis=1)
        if np.all((distance > DISTINCT_POSITION_M) | (angle > DISTINCT_ROTATION_RAD)):
            kept = np.concatenate([kept, m[None]])
    if len(kept) < minimum:
        raise CalibrationError(
            f"{what}: {len(flange)} pairs but only {len(kept)} distinct robot poses; at least "
            f"{minimum} distinct poses are needed (thesis 6.1.1: the more pairs the better)"
        )
    relative = Rotation.from_matrix(flange[:, :3, :3] @ flange[0, :3, :3].T).as_rotvec()
    _, spread, axes = np.linalg.svd(relative, full_matrices=False)
    first, second = spread[:2] / math.sqrt(len(flange))
    if first < MIN_ROTATION_SPREAD_RAD:
        raise CalibrationError(
            f"{what}: the flange keeps one orientation in all pairs (RMS turn "
            f"{math.degrees(first):.3f}°), so the reflector offset cannot be told apart from "
            "T_world_base; turn the flange about two axes between the poses (10-30° is good)"
        )
    if second < MIN_ROTATION_SPREAD_RAD:
        axis = ", ".join(f"{c:+.3f}" for c in axes[0])
        raise CalibrationError(
            f"{what}: the flange rotations are all about one axis (≈ ({axis}) in base); "
            f"their spread about any other axis is only {math.degrees(second):.3f}°, so the "
            "unknowns are not determined along that axis. Add poses that also rotate about a "
            f"second axis (≥ {math.degrees(MIN_ROTATION_SPREAD_RAD):g}° RMS; 10-30° is good)"
        )


@dataclass(frozen=True)
class CoOptimisation:
    """The two fixed transforms of the kinematic loop and how well they fit (eq. 6.1)."""

    T_world_base: Pose
    T_flange_reflector: Pose
    statistics: FitStatistics


@dataclass(frozen=True)
class PositionCoOptimisation:
    """T_world_base and the reflector's offset from the flange, from positions only."""

    T_world_base: Pose
    p_flange_reflector: NDArray[np.float64]
    statistics: FitStatistics


def closed_form(
    T_base_flange: Sequence[Pose], T_world_reflector: Sequence[Pose]
) -> tuple[Pose, Pose]:
    """A direct estimate of (T_world_base, T_flange_reflector): the starting point of the fit.

    With X = T_world_base, each pair of pairs gives B_ij·X = X·A_ij for the relative
    motions A_ij = T_base_flange_j·T_base_flange_i⁻¹ and B_ij = T_world_reflector_j ·
    T_world_reflector_i⁻¹ (from eq. 6.1). Rotation: the rotation vectors obey
    β_ij = X.rot·α_ij, solved by SVD (Park & Martin 1994). Translation: stacked linear
    least squares (B_ij.rot − I)·X.pos = X.rot·A_ij.pos − B_ij.pos. Then
    T_flange_reflector is the mean of (X·T_base_flange_i)⁻¹·T_world_reflector_i.
    """
    flange = _stack(T_base_flange, "T_base_flange")
    reflector = _stack(T_world_reflector, "T_world_reflector")
    i, j = np.triu_indices(len(flange), k=1)
    a = flange[j] @ _inverse(flange[i])
    b = reflector[j] @ _inverse(reflector[i])
    alpha = Rotation.from_matrix(a[:, :3, :3]).as_rotvec()
    beta = Rotation.from_matrix(b[:, :3, :3]).as_rotvec()
    angle = np.linalg.norm(alpha, axis=1)
    usable = (angle > 1e-3) & (angle < math.pi - 1e-2)  # a tiny or half turn's axis is noise
    if np.count_nonzero(usable) < 2:
        raise CalibrationError(
            "co-optimisation: fewer than two relative motions with a usable rotation "
            "(between 0.06° and 179°); rotate the flange between the poses"
        )
    a, b, alpha, beta = a[usable], b[usable], alpha[usable], beta[usable]
    rotation, _ = Rotation.align_vectors(beta, alpha)
    lhs = (b[:, :3, :3] - np.eye(3)).reshape(-1, 3)
    rhs = (a[:, :3, 3] @ rotation.as_matrix().T - b[:, :3, 3]).ravel()
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    T_world_base = Pose(rotation, t)
    offsets = [(T_world_base @ Pose.from_matrix(f)).inv() @ Pose.from_matrix(m)
               for f, m in zip(flange, reflector, strict=True)]  # fmt: skip
    return T_world_base, mean_pose(offsets)


def co_optimise(
    T_base_flange: Sequence[Pose],
    T_world_reflector: Sequence[Pose],
    *,
    initial: tuple[Pose, Pose] | None = None,
    sigma_position_m: float = DEFAULT_SIGMA_POSITION_M,
    sigma_rotation_rad: float = DEFAULT_SIGMA_ROTATION_RAD,
) -> CoOptimisation:
    """T_world_base and T_flange_reflector from N ≥ 3 pairs (thesis eqs. 6.1-6.6).

    ``initial`` is a rough (T_world_base, T_flange_reflector), e.g. from the cell
    description and a hand measurement; without it the `closed_form` estimate is used.
    The σ weight the position residual (m) against the rotation residual (rad) and
    should describe the whole residual of a pair: tracker noise plus the robot's
    unmodelled pose error. Only their ratio changes the estimate; the reported
    covariance is scaled by the a-posteriori variance factor, so it holds even when
    their absolute size is off.
    """
    what = "co-optimisation of T_world_base and T_flange_reflector"
    if len(T_base_flange) != len(T_world_reflector):
        raise CalibrationError(
            f"{what}: {len(T_base_flange)} robot poses but {len(T_world_reflector)} "
            "tracker measurements; they must pair up"
        )
    _check_sigmas(sigma_position_m=sigma_position_m, sigma_rotation_rad=sigma_rotation_rad)
    flange = _stack(T_base_flange, "T_base_flange")
    reflector = _stack(T_world_reflector, "T_world_reflector")
    _check_flange_poses(flange, 3, what)
    X0, Y0 = initial if initial is not None else closed_form(T_base_flange, T_world_reflector)
    x0_m, y0_m = X0.matrix, Y0.matrix
    measured_rot_t = np.transpose(reflector[:, :3, :3], (0, 2, 1))

    def predicted(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return perturbed(x0_m, x[:6]) @ flange @ perturbed(y0_m, x[6:])  # eq. 6.1, left side

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        p = predicted(x)
        r_pos = (p[:, :3, 3] - reflector[:, :3, 3]) / sigma_position_m
        r_rot = Rotation.from_matrix(measured_rot_t @ p[:, :3, :3]).as_rotvec()
        return np.concatenate([r_pos.ravel(), (r_rot / sigma_rotation_rad).ravel()])

    names = [f"T_world_base.{n}" for n in _POSE_NAMES]
    names += [f"T_flange_reflector.{n}" for n in _POSE_NAMES]
    solution = solve(residuals, np.zeros(12), names, [slice(3, 6), slice(9, 12)], what)
    p = predicted(solution.x)
    position_residuals = np.linalg.norm(p[:, :3, 3] - reflector[:, :3, 3], axis=1)
    rotation_residuals = np.asarray(
        Rotation.from_matrix(measured_rot_t @ p[:, :3, :3]).magnitude(), dtype=np.float64
    )
    return CoOptimisation(
        T_world_base=pose_from_matrix(perturbed(x0_m, solution.x[:6])),
        T_flange_reflector=pose_from_matrix(perturbed(y0_m, solution.x[6:])),
        statistics=FitStatistics.of(solution, position_residuals, rotation_residuals),
    )


def _check_sigmas(**sigmas: float) -> None:
    for name, value in sigmas.items():
        if not (math.isfinite(value) and value > 0.0):
            raise CalibrationError(f"{name} must be a positive number, got {value}")


def _alternating_start(
    flange: NDArray[np.float64], positions: NDArray[np.float64], offset: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Alternate a rigid fit for T_world_base (given the offset) and linear least squares
    for the offset (given T_world_base); each step lowers the same cost."""
    world_base = np.eye(4)
    for _ in range(200):
        in_base = np.einsum("nij,j->ni", flange[:, :3, :3], offset) + flange[:, :3, 3]
        world_base = kabsch(in_base, positions)
        in_base_measured = (positions - world_base[:3, 3]) @ world_base[:3, :3]
        lhs = flange[:, :3, :3].reshape(-1, 3)
        rhs = (in_base_measured - flange[:, :3, 3]).ravel()
        new_offset = np.asarray(np.linalg.lstsq(lhs, rhs, rcond=None)[0], dtype=float)
        done = np.linalg.norm(new_offset - offset) < 1e-10
        offset = new_offset
        if done:
            break
    return world_base, offset


def co_optimise_positions(
    T_base_flange: Sequence[Pose],
    p_world_reflector: ArrayLike,
    *,
    initial: tuple[Pose, ArrayLike] | None = None,
    sigma_position_m: float = DEFAULT_SIGMA_POSITION_M,
) -> PositionCoOptimisation:
    """T_world_base and p_flange_reflector from N ≥ 3 pairs of poses and positions.

    Eq. 6.1 with only the translation measured: T_world_base · T_base_flange_i ·
    p_flange_reflector = p_world_reflector_i, for a 3DOF tracker (FARO ION) or a ball
    prism on the flange. The reflector's orientation is neither known nor needed.
    Nine unknowns; the flange must take at least three orientations that rotate about
    two axes, or the offset cannot be told apart from T_world_base's translation.
    Without ``initial`` the start comes from alternating rigid fits and linear solves
    from a zero offset.
    """
    what = "position-only co-optimisation of T_world_base and p_flange_reflector"
    flange = _stack(T_base_flange, "T_base_flange")
    positions = check_points(p_world_reflector, "p_world_reflector", 0)
    if len(flange) != len(positions):
        raise CalibrationError(
            f"{what}: {len(flange)} robot poses but {len(positions)} tracker positions; "
            "they must pair up"
        )
    _check_sigmas(sigma_position_m=sigma_position_m)
    _check_flange_poses(flange, 3, what)
    if initial is None:
        x0_m, p0 = _alternating_start(flange, positions, np.zeros(3))
    else:
        x0_m, p0 = initial[0].matrix, np.asarray(initial[1], dtype=float).reshape(3)

    def predicted(x: NDArray[np.float64]) -> NDArray[np.float64]:
        world_base = perturbed(x0_m, x[:6])
        in_base: NDArray[np.float64] = (
            np.einsum("nij,j->ni", flange[:, :3, :3], p0 + x[6:]) + flange[:, :3, 3]
        )
        return in_base @ world_base[:3, :3].T + world_base[:3, 3]

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return ((predicted(x) - positions) / sigma_position_m).ravel()

    names = [f"T_world_base.{n}" for n in _POSE_NAMES]
    names += [f"p_flange_reflector.{n}" for n in ("x", "y", "z")]
    solution = solve(residuals, np.zeros(9), names, [slice(3, 6)], what)
    position_residuals = np.linalg.norm(predicted(solution.x) - positions, axis=1)
    return PositionCoOptimisation(
        T_world_base=pose_from_matrix(perturbed(x0_m, solution.x[:6])),
        p_flange_reflector=p0 + solution.x[6:],
        statistics=FitStatistics.of(solution, position_residuals),
    )
