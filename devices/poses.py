"""Poses between 4×4 numpy matrices and bus messages, without scipy in the agents' hot loops.

An agent publishes a pose every 4 ms; `PoseModel.from_pose` goes through scipy's `Rotation`
(15-100 µs a call). These conversions are plain Python (a few µs) and exact to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cell.pose_model import PoseModel

__all__ = ["matrix_of", "pose_model", "quat_wxyz"]


def quat_wxyz(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The scalar-first unit quaternion of a rotation matrix, q0 ≥ 0 (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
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


def pose_model(T: NDArray[np.float64]) -> PoseModel:
    """The message form of a 4×4 transform (position in m, scalar-first quaternion)."""
    p = T[:3, 3]
    return PoseModel.model_construct(
        position_m=(float(p[0]), float(p[1]), float(p[2])), quat_wxyz=quat_wxyz(T[:3, :3])
    )


def matrix_of(pose: PoseModel) -> NDArray[np.float64]:
    """The 4×4 transform of a pose message."""
    w, x, y, z = pose.quat_wxyz
    T = np.eye(4)
    T[:3, :3] = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
    T[:3, 3] = pose.position_m
    return T
