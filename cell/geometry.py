"""Rigid transforms in three dimensions - SE(3) - with the thesis's conventions.

Sources: Sunnanbo 2003 (seed 003) chapter 3. Units are SI: metres and radians.
A `Pose` named ``T_a_b`` is the pose of frame ``b`` in frame ``a``:
``p_a = T_a_b.apply(p_b)`` and ``T_a_c = T_a_b @ T_b_c`` (thesis eq. 3.24).
Quaternions are scalar-first ``(q0, q1, q2, q3)`` as in the thesis and ABB
(thesis table 3.1). Every rotation conversion goes through
`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from cell.se3 import invert_transform

__all__ = [
    "Pose",
    "PoseError",
    "check_position",
    "check_quaternion",
    "check_rotation_matrix",
    "check_transform",
    "interpolate",
    "mean_pose",
    "pose_error",
]

QUATERNION_NORM_TOLERANCE = 1e-4
"""|‖q‖ − 1| accepted before a quaternion is refused; 1e-4 admits 4-decimal CAD exports."""

ORTHONORMAL_TOLERANCE = 1e-6
"""max |RᵀR − I| accepted for a rotation matrix."""

_GIMBAL_EPS = 1e-7  # rad from β = ±π/2; scipy's own gimbal threshold


def _as_float_array(value: ArrayLike, name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric with shape {shape}, got {value!r}") from exc
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def check_position(position: ArrayLike, name: str = "position") -> NDArray[np.float64]:
    """Return ``position`` as a finite float vector of shape (3,) or raise `ValueError`."""
    return _as_float_array(position, name, (3,))


def check_quaternion(
    quaternion: ArrayLike,
    name: str = "quaternion",
    tolerance: float = QUATERNION_NORM_TOLERANCE,
) -> NDArray[np.float64]:
    """Return a scalar-first unit quaternion, renormalised, or raise `ValueError`.

    The norm must lie within ``tolerance`` of 1: a quaternion that is far from
    unit length is a data error (thesis 3.2.2), not something to normalise away.
    """
    q = _as_float_array(quaternion, name, (4,))
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > tolerance:
        raise ValueError(
            f"{name} {q.tolist()} is not a unit quaternion: its norm is {norm:.6g}, "
            f"expected 1 within {tolerance:g} (scalar-first q0, q1, q2, q3)"
        )
    return q / norm


def check_rotation_matrix(
    matrix: ArrayLike, name: str = "rotation matrix", tolerance: float = ORTHONORMAL_TOLERANCE
) -> NDArray[np.float64]:
    """Return a proper orthonormal 3×3 matrix or raise `ValueError` (thesis eq. 3.2)."""
    m = _as_float_array(matrix, name, (3, 3))
    deviation = float(np.max(np.abs(m.T @ m - np.eye(3))))
    if deviation > tolerance:
        raise ValueError(
            f"{name} is not orthonormal: max |RᵀR − I| is {deviation:.3g}, "
            f"expected at most {tolerance:g}"
        )
    if np.linalg.det(m) < 0.0:
        raise ValueError(f"{name} is a reflection (determinant −1), not a rotation")
    return m


def check_transform(matrix: ArrayLike, name: str = "transform") -> NDArray[np.float64]:
    """Return a valid 4×4 homogeneous transform or raise `ValueError` (thesis eq. 3.23)."""
    m = _as_float_array(matrix, name, (4, 4))
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=ORTHONORMAL_TOLERANCE):
        raise ValueError(f"{name} must have last row (0, 0, 0, 1), got {m[3].tolist()}")
    check_rotation_matrix(m[:3, :3], f"rotation part of {name}")
    return m


class Pose:
    """A rigid transform: rotate, then translate (thesis eq. 3.23).

    Immutable. Build it with the ``from_*`` constructors; read it back as a
    matrix, a scalar-first quaternion or thesis Euler Z'Y'X' angles. It holds
    the 4×4 matrix, so composing and inverting cost a matrix product; the scipy
    `Rotation` is made on first use, for conversions.
    """

    __slots__ = ("_matrix", "_rotation")

    def __init__(self, rotation: Rotation, position: ArrayLike) -> None:
        if not isinstance(rotation, Rotation) or not rotation.single:
            raise ValueError(f"rotation must be a single scipy Rotation, got {rotation!r}")
        m = np.eye(4)
        m[:3, :3] = rotation.as_matrix()
        m[:3, 3] = check_position(position)
        self._matrix = m
        self._rotation: Rotation | None = rotation

    @classmethod
    def from_matrix_unchecked(cls, matrix: NDArray[np.float64]) -> Pose:
        """Wrap a 4×4 float64 matrix known to be a rigid transform, without validation.

        For hot paths whose matrix is a product of valid poses; anything from outside
        (a file, a message, a user) goes through :meth:`from_matrix`. The matrix is not
        copied, so the caller must not modify it afterwards.
        """
        pose = cls.__new__(cls)
        pose._matrix = matrix
        pose._rotation = None
        return pose

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def identity(cls) -> Pose:
        return cls.from_matrix_unchecked(np.eye(4))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike, name: str = "transform") -> Pose:
        m = check_transform(matrix, name).copy()
        m[3] = (0.0, 0.0, 0.0, 1.0)
        return cls.from_matrix_unchecked(m)

    @classmethod
    def from_quat(
        cls, position: ArrayLike, quaternion: ArrayLike, name: str = "quaternion"
    ) -> Pose:
        """Position in metres and a scalar-first unit quaternion (q0, q1, q2, q3)."""
        q = check_quaternion(quaternion, name)
        return cls(Rotation.from_quat(q, scalar_first=True), position)

    @classmethod
    def from_euler_zyx(cls, position: ArrayLike, alpha: float, beta: float, gamma: float) -> Pose:
        """Euler Z'Y'X' angles in radians: α about z, then β about y', then γ about x''.

        R = Rz(α)·Ry(β)·Rx(γ), thesis eq. 3.4 (Craig eq. 2.64); table 3.3 names
        α roll (z), β pitch (y), γ yaw (x).
        """
        angles = _as_float_array([alpha, beta, gamma], "Euler angles (α, β, γ)", (3,))
        return cls(Rotation.from_euler("ZYX", angles), position)

    @classmethod
    def from_vector6(cls, vector: ArrayLike) -> Pose:
        """The thesis's 6-vector (x, y, z, γ, β, α) of section 3.3, in m and rad."""
        v = _as_float_array(vector, "pose vector (x, y, z, γ, β, α)", (6,))
        return cls.from_euler_zyx(v[:3], alpha=v[5], beta=v[4], gamma=v[3])

    @classmethod
    def from_rotvec(cls, position: ArrayLike, rotvec: ArrayLike) -> Pose:
        """Position in metres and a rotation vector (axis × angle, rad)."""
        r = _as_float_array(rotvec, "rotation vector", (3,))
        return cls(Rotation.from_rotvec(r), position)

    @classmethod
    def from_translation(cls, position: ArrayLike) -> Pose:
        m = np.eye(4)
        m[:3, 3] = check_position(position)
        return cls.from_matrix_unchecked(m)

    # -- views -----------------------------------------------------------------------
    @property
    def position(self) -> NDArray[np.float64]:
        """Translation in metres (a read-only view)."""
        view = self._matrix[:3, 3]
        view.flags.writeable = False
        return view

    @property
    def rotation_matrix(self) -> NDArray[np.float64]:
        """The 3×3 rotation (a read-only view)."""
        view = self._matrix[:3, :3]
        view.flags.writeable = False
        return view

    @property
    def rotation(self) -> Rotation:
        if self._rotation is None:
            self._rotation = Rotation.from_matrix(self._matrix[:3, :3], assume_valid=True)
        return self._rotation

    @property
    def quat(self) -> NDArray[np.float64]:
        """Scalar-first unit quaternion with q0 ≥ 0 (the sign is not significant)."""
        return np.asarray(self.rotation.as_quat(canonical=True, scalar_first=True), dtype=float)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 4×4 homogeneous matrix (a copy)."""
        return self._matrix.copy()

    @property
    def rotvec(self) -> NDArray[np.float64]:
        return np.asarray(self.rotation.as_rotvec(), dtype=float)

    @property
    def euler_zyx(self) -> tuple[float, float, float]:
        """(α, β, γ) of thesis eqs. 3.5-3.13, with β in [−π/2, π/2].

        At β = ±π/2 only α ∓ γ is defined; the thesis sets α = 0 and takes γ
        from eq. 3.10 (β = π/2) or eq. 3.13 (β = −π/2). scipy sets γ = 0 there
        instead, so that case is resolved here.
        """
        alpha, beta, gamma = self.rotation.as_euler("ZYX", suppress_warnings=True)
        if abs(abs(beta) - math.pi / 2) <= _GIMBAL_EPS:
            r = self._matrix
            if beta > 0:
                return 0.0, math.pi / 2, math.atan2(r[0, 1], r[1, 1])  # eqs. 3.8-3.10
            return 0.0, -math.pi / 2, -math.atan2(r[0, 1], r[1, 1])  # eqs. 3.11-3.13
        return float(alpha), float(beta), float(gamma)

    @property
    def vector6(self) -> NDArray[np.float64]:
        """The thesis's 6-vector (x, y, z, γ, β, α), section 3.3."""
        alpha, beta, gamma = self.euler_zyx
        return np.array([*self._matrix[:3, 3], gamma, beta, alpha])

    # -- algebra ---------------------------------------------------------------------
    def __matmul__(self, other: Pose) -> Pose:
        """Composition: ``T_a_b @ T_b_c == T_a_c``."""
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose.from_matrix_unchecked(self._matrix @ other._matrix)

    def inv(self) -> Pose:
        """``T_a_b.inv() == T_b_a`` (thesis eq. 3.24): Rᵀ and −Rᵀ·t."""
        return Pose.from_matrix_unchecked(invert_transform(self._matrix))

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map points of shape (3,) or (N, 3) from the child frame into the parent frame."""
        p = np.asarray(points, dtype=float)
        if p.shape != (3,) and (p.ndim != 2 or p.shape[1] != 3):
            raise ValueError(f"points must have shape (3,) or (N, 3), got {p.shape}")
        return p @ self._matrix[:3, :3].T + self._matrix[:3, 3]

    def isclose(self, other: Pose, atol_m: float = 1e-9, atol_rad: float = 1e-9) -> bool:
        err = pose_error(self, other)
        return err.position_m <= atol_m and err.rotation_rad <= atol_rad

    def __repr__(self) -> str:
        p = ", ".join(f"{v:.6f}" for v in self._matrix[:3, 3])
        q = ", ".join(f"{v:.6f}" for v in self.quat)
        return f"Pose(position_m=({p}), quat_wxyz=({q}))"


class PoseError(NamedTuple):
    """Error of a controlled point: ε_p in metres and ε_r in radians."""

    position_m: float
    rotation_rad: float


def pose_error(reference: Pose, measured: Pose) -> PoseError:
    """ε_p = ‖B.pos − L.pos‖ and ε_r = 2·arccos(|q0|) of B.rot·L.rotᵀ (thesis 4.15-4.16).

    Both are taken about the controlled point, so they are unchanged when the
    whole world is re-expressed in another frame. The angle is evaluated as
    2·atan2(‖q1..3‖, |q0|), equal to 2·arccos(|q0|) but exact for small angles.
    """
    position = float(np.linalg.norm(reference.position - measured.position))
    relative = reference.rotation_matrix @ measured.rotation_matrix.T
    rotation = float(Rotation.from_matrix(relative, assume_valid=True).magnitude())
    return PoseError(position, rotation)


def _check_weights(weights: ArrayLike | None, count: int) -> NDArray[np.float64]:
    if weights is None:
        return np.full(count, 1.0 / count)
    w = np.asarray(weights, dtype=float)
    if w.shape != (count,):
        raise ValueError(f"weights must have shape ({count},), one per pose, got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError(f"weights must be finite and non-negative, got {w.tolist()}")
    total = float(w.sum())
    if total <= 0.0:
        raise ValueError("weights must not all be zero")
    return w / total


def mean_pose(poses: Sequence[Pose], weights: ArrayLike | None = None) -> Pose:
    """Weighted mean of N poses: arithmetic mean of positions, chordal L2 mean of rotations.

    The rotation mean is scipy's `Rotation.mean`, which equals the eigenvector
    quaternion mean (Markley et al. 2007). It is correct for any N and
    insensitive to quaternion sign; thesis 3.2.5 gives slerp for N = 2 only.
    """
    if len(poses) == 0:
        raise ValueError("mean_pose needs at least one pose")
    w = _check_weights(weights, len(poses))
    positions = np.stack([p.position for p in poses])
    rotations = Rotation.from_matrix(
        np.stack([p.rotation_matrix for p in poses]), assume_valid=True
    )
    return Pose(rotations.mean(weights=w), w @ positions)


def interpolate(start: Pose, end: Pose, fraction: float) -> Pose:
    """Pose a ``fraction`` of the way from ``start`` to ``end``: lerp and slerp (eq. 3.21)."""
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must lie in [0, 1], got {fraction}")
    key_rotations = Rotation.concatenate([start.rotation, end.rotation])
    rotation = Slerp([0.0, 1.0], key_rotations)([fraction])[0]
    position = start.position + (end.position - start.position) * fraction
    return Pose(rotation, position)
