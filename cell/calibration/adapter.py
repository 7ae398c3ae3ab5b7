"""T_capto_reflector, the reflector's Capto adapter, from 6DOF poses and ball-prism points.

The 6DOF reflector reaches every Capto through one adapter, T_capto_reflector (A): a probe
of a module is T_world_reflector · A⁻¹, and the reflector on c2 sees the chuck through it.
Its error shifts every module by itself, and no tracker reading of the reflector can see it.

The adapter clamps on a male Capto in the Capto's indexed orientations (k · 360°/n about
the capto's z). With the reflector on one fixed Capto C in orientations k, the tracker sees

    T_world_reflector(k) = C · Rz(θ_k) · A                                    (1)

A screw Z = Rz(φ)·Tz(t) about and along the capto's axis commutes with every Rz(θ_k), so
C·Z⁻¹ and Z·A give the same poses: the indexed poses determine only 4 of A's 6 degrees of
freedom (its tilt and its offset across the axis), never its turn about nor its offset
along the axis, however many orientations are measured. Those two come from the Capto's
own surfaces, probed with the 1.5-inch ball prism (centres r = 19.05 mm off the surface):

- the face, the plane z = 0 of the capto frame: centres at z = r;
- the polygon's flats, the planes n_j · x = w (n_j in the xy-plane): centres at n_j · x = w + r.

The face fixes z and the tilt; one flat, with points along it, the turn about z. Three
flats at 120° also fix the offset across the axis, so that A is determined by a single
orientation (k = 0) too: that is how the cell calibrates it, because its elbow adapter
faces 120° away from the tracker at the other two indexes (docs/calibration.md).

The fit solves (1) and the surface conditions together by least squares: C and A each as
six parameters about the start (C·T(δ_C) and T(δ_A)·A, T(δ) a turn δφ then a shift δt, both
in the capto's axes, so that the two unobservable directions are exactly δ_C = −δ_A along
t_z and φ_z), pose residuals divided by σ_position and σ_rotation, point residuals by
σ_point. The solver's rank check names what the data leave undetermined.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence, Sized
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from cell.calibration.fit import (
    BALL_PRISM_RADIUS_M,
    CalibrationError,
    FitStatistics,
    check_points,
    pose_from_matrix,
    solve,
)
from cell.geometry import Pose

__all__ = ["CAPTO_C6", "AdapterFit", "CaptoGeometry", "fit_reflector_adapter", "index_rotation"]


@dataclass(frozen=True)
class CaptoGeometry:
    """A male Capto's surfaces in its own frame (z out of the face, origin on the axis in
    the face): the face to ``face_radius_m``, and the tri-lobe polygon's three flats at
    ``flat_distance_m`` from the axis, outward normals at ``flat_angles_rad`` in the
    xy-plane, ``flat_half_length_m`` either side of their middle, up to ``flat_height_m``
    above the face."""

    face_radius_m: float
    flat_distance_m: float
    flat_angles_rad: tuple[float, float, float]
    flat_half_length_m: float
    flat_height_m: float

    def flat_axes(self, j: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The outward normal and the direction along flat ``j``."""
        a = self.flat_angles_rad[j]
        normal = np.array([math.cos(a), math.sin(a), 0.0])
        return normal, np.array([-math.sin(a), math.cos(a), 0.0])


CAPTO_C6 = CaptoGeometry(
    face_radius_m=31.5e-3,
    flat_distance_m=22e-3,
    flat_angles_rad=(math.pi / 2, math.pi / 2 + 2 * math.pi / 3, math.pi / 2 + 4 * math.pi / 3),
    flat_half_length_m=14e-3,
    flat_height_m=25e-3,
)
"""The cell's Capto (C6, Ø63 mm): the dimensions the adapter fit and the simulation share
(an assumption of this product: a real Capto's polygon is lobed, its flats here are flat)."""

PARAMETERS = (
    "capto.x",
    "capto.y",
    "capto.z",
    "capto.rx",
    "capto.ry",
    "capto.rz",
    "adapter.x",
    "adapter.y",
    "adapter.z",
    "adapter.rx",
    "adapter.ry",
    "adapter.rz",
)
"""The unknowns, in the capto's axes: C's correction, then A's."""


@dataclass(frozen=True)
class AdapterFit:
    T_world_capto: Pose
    T_capto_reflector: Pose
    statistics: FitStatistics
    """Position residuals per item (poses, then face, then flat points); rotation residuals
    per pose. ``parameter_std`` is 1σ of the twelve parameters (`PARAMETERS`), scaled by σ₀²."""
    rms_by_set_m: dict[str, float]

    def adapter_std(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """1σ of A's offset and turn per capto axis (m, rad)."""
        std = self.statistics.parameter_std
        position = np.array([std[f"adapter.{a}"] for a in "xyz"])
        rotation = np.array([std[f"adapter.r{a}"] for a in "xyz"])
        return position, rotation


def _transform(delta: NDArray[np.float64]) -> NDArray[np.float64]:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(delta[3:6]).as_matrix()
    m[:3, 3] = delta[:3]
    return m


def index_rotation(index: int, indexes: int) -> NDArray[np.float64]:
    """Rz(index · 360°/indexes) as a 4×4: the adapter's turn at a Capto index."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 2.0 * math.pi * index / indexes]).as_matrix()
    return m


def fit_reflector_adapter(
    reflector_poses: Sequence[tuple[int, Pose]],
    face_points: ArrayLike = (),
    flat_points: Mapping[int, ArrayLike] | None = None,
    *,
    initial_adapter: Pose,
    indexes: int = 3,
    capto: CaptoGeometry = CAPTO_C6,
    sigma_position_m: float = 20e-6,
    sigma_rotation_rad: float = 1.7e-4,
    sigma_point_m: float = 20e-6,
    ball_radius_m: float = BALL_PRISM_RADIUS_M,
) -> AdapterFit:
    """T_world_capto and T_capto_reflector from ``(index, T_world_reflector)`` pairs and
    ball-centre points (world) on the capto's face and on its flats ``{j: points}``.

    ``initial_adapter`` is the nominal adapter, the start; the capto starts where the first
    pose puts it through it. The σ weigh the three kinds of data; the covariance is scaled
    by the fit's own σ₀², so only their ratios change the estimate.
    """
    if not reflector_poses:
        raise CalibrationError("adapter fit: at least one 6DOF pose of the reflector is needed")
    for index, _ in reflector_poses:
        if not 0 <= index < indexes:
            raise CalibrationError(
                f"adapter fit: index {index} is not one of the Capto's {indexes} orientations"
            )
    no_face = isinstance(face_points, Sized) and len(face_points) == 0
    face = np.empty((0, 3)) if no_face else check_points(face_points, "Capto face points", 0)
    flats = {
        int(j): check_points(points, f"Capto flat {j} points", 1)
        for j, points in (flat_points or {}).items()
    }
    for j in flats:
        if not 0 <= j < len(capto.flat_angles_rad):
            raise CalibrationError(
                f"adapter fit: no flat {j}; the Capto has {len(capto.flat_angles_rad)}"
            )
    for name, sigma in (
        ("sigma_position_m", sigma_position_m),
        ("sigma_rotation_rad", sigma_rotation_rad),
        ("sigma_point_m", sigma_point_m),
    ):
        if not (math.isfinite(sigma) and sigma > 0.0):
            raise CalibrationError(f"adapter fit: {name} must be positive, got {sigma}")
    r = ball_radius_m
    A0 = initial_adapter.matrix
    k0, W0 = reflector_poses[0]
    C0 = W0.matrix @ np.linalg.inv(index_rotation(k0, indexes) @ A0)
    turns = [index_rotation(k, indexes) for k, _ in reflector_poses]
    measured = [W.matrix for _, W in reflector_poses]
    normals = {j: capto.flat_axes(j)[0] for j in flats}

    def unpack(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return C0 @ _transform(x[:6]), _transform(x[6:]) @ A0

    def in_capto(C: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
        return (points - C[:3, 3]) @ C[:3, :3]

    def pose_residuals(
        C: NDArray[np.float64], A: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        position, rotation = [], []
        for turn, W in zip(turns, measured, strict=True):
            E = np.linalg.inv(C @ turn @ A) @ W
            position.append(E[:3, 3])
            rotation.append(Rotation.from_matrix(E[:3, :3]).as_rotvec())
        return np.array(position), np.array(rotation)

    def point_residuals(C: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        face_r = in_capto(C, face)[:, 2] - r if len(face) else np.empty(0)
        flat_r = [
            in_capto(C, points) @ normals[j] - (capto.flat_distance_m + r)
            for j, points in flats.items()
        ]
        return face_r, np.concatenate(flat_r) if flat_r else np.empty(0)

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        C, A = unpack(x)
        position, rotation = pose_residuals(C, A)
        face_r, flat_r = point_residuals(C)
        return np.concatenate(
            [
                position.ravel() / sigma_position_m,
                rotation.ravel() / sigma_rotation_rad,
                face_r / sigma_point_m,
                flat_r / sigma_point_m,
            ]
        )

    solution = solve(
        residuals,
        np.zeros(12),
        PARAMETERS,
        [slice(3, 6), slice(9, 12)],
        "reflector adapter fit (T_capto_reflector)",
    )
    C, A = unpack(solution.x)
    position, rotation = pose_residuals(C, A)
    face_r, flat_r = point_residuals(C)
    per_pose_p = np.linalg.norm(position, axis=1)
    per_pose_r = np.linalg.norm(rotation, axis=1)
    statistics = FitStatistics.of(
        solution,
        np.concatenate([per_pose_p, np.abs(face_r), np.abs(flat_r)]),
        per_pose_r,
    )

    def rms(values: NDArray[np.float64]) -> float:
        return float(np.sqrt(np.mean(values**2))) if len(values) else 0.0

    return AdapterFit(
        T_world_capto=pose_from_matrix(C),
        T_capto_reflector=pose_from_matrix(A),
        statistics=statistics,
        rms_by_set_m={"poses": rms(per_pose_p), "face": rms(face_r), "flats": rms(flat_r)},
    )
