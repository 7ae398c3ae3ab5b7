"""Rotations and rigid transforms on plain numpy arrays - SO(3) and SE(3) - for hot paths.

The compensation law, the agents' 250 Hz loops and the simulation convert between rotation
vectors, matrices and quaternions thousands of times a second, where scipy's `Rotation`
costs 15-100 µs a call; these cost a few µs (`cell bench se3` measures both). They trust
their input: a 3×3 or 4×4 float array that is already a rotation or a rigid transform,
as a product of valid poses is. Whatever comes from outside (a file, a message, a user) is
checked first by `cell.geometry` (`check_transform`, `check_quaternion`), which is also
where `Pose` lives. Quaternions are scalar-first (q0, q1, q2, q3), as in the thesis.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "invert_transform",
    "matrix_from_quat_wxyz",
    "matrix_from_rotvec",
    "norm3",
    "quat_wxyz_from_matrix",
    "rotvec_from_matrix",
    "transform_from_quat_wxyz",
    "transform_from_rotvec",
]

_SMALL_ANGLE = 1e-4  # rad; below it the Taylor series of exp/log are exact to 1e-17


def norm3(v: NDArray[np.float64]) -> float:
    """The Euclidean norm of a 3-vector, without numpy's dispatch."""
    return math.hypot(float(v[0]), float(v[1]), float(v[2]))


def matrix_from_rotvec(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues' formula R = I + a·[v]× + b·[v]×², the matrix of a rotation vector (rad).

    a = sin θ / θ and b = (1 − cos θ) / θ², by their Taylor series for small θ.
    """
    x, y, z = float(rotvec[0]), float(rotvec[1]), float(rotvec[2])
    theta2 = x * x + y * y + z * z
    if theta2 < _SMALL_ANGLE**2:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array(
        [
            [1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
            [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
            [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)],
        ]
    )


def rotvec_from_matrix(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vector (axis × angle, angle in [0, π]) of a rotation matrix."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    cos = min(1.0, max(-1.0, (r00 + r11 + r22 - 1.0) / 2.0))
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # sin θ · axis
    sin = math.sqrt(wx * wx + wy * wy + wz * wz)
    theta = math.atan2(sin, cos)
    if theta < _SMALL_ANGLE:
        scale = 1.0 + theta * theta / 6.0
    elif sin > 0.1 or cos > 0.0:
        scale = theta / sin
    else:
        # Near π, sin θ carries no precision: (R + Rᵀ)/2 − cos θ·I = (1 − cos θ)·n·nᵀ gives n.
        outer = 0.5 * (rotation + rotation.T) - cos * np.eye(3)
        j = int(np.argmax(np.diag(outer)))
        axis = outer[:, j] / math.sqrt(outer[j, j] * (1.0 - cos))
        if axis[0] * wx + axis[1] * wy + axis[2] * wz < 0.0:
            axis = -axis
        return np.asarray(axis * theta, dtype=np.float64)
    return np.array([wx * scale, wy * scale, wz * scale])


def invert_transform(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverse of a rigid transform: Rᵀ and −Rᵀ·t (thesis eq. 3.24)."""
    out = np.eye(4)
    rt = T[:3, :3].T
    out[:3, :3] = rt
    out[:3, 3] = -rt @ T[:3, 3]
    return out


def transform_from_rotvec(
    rotvec: NDArray[np.float64], translation: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The 4×4 transform that rotates by ``rotvec`` (rad) and then translates (m)."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(rotvec)
    T[:3, 3] = translation
    return T


def quat_wxyz_from_matrix(rotation: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The scalar-first unit quaternion of a rotation matrix, q0 ≥ 0 (Shepperd's method).

    Thesis eqs. 3.15-3.19 divide by q0, which fails near a half turn; Shepperd's method
    divides by the largest of the four instead.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / norm, x / norm, y / norm, z / norm)


def matrix_from_quat_wxyz(
    quat_wxyz: tuple[float, float, float, float] | NDArray[np.float64],
) -> NDArray[np.float64]:
    """The rotation matrix of a scalar-first unit quaternion (thesis eq. 3.14)."""
    w, x, y, z = quat_wxyz
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def transform_from_quat_wxyz(
    quat_wxyz: tuple[float, float, float, float] | NDArray[np.float64],
    translation: tuple[float, float, float] | NDArray[np.float64],
) -> NDArray[np.float64]:
    """The 4×4 transform of a scalar-first unit quaternion and a translation (m)."""
    w, x, y, z = quat_wxyz
    px, py, pz = translation
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), px],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), py],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), pz],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=np.float64,
    )
