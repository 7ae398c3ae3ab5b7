"""Poses between 4×4 numpy matrices and bus messages, without scipy in the agents' hot loops.

An agent publishes a pose every 4 ms; `PoseModel.from_pose` goes through scipy's `Rotation`
(15-100 µs a call). These conversions use `cell.se3` (a few µs) and are exact to rounding.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cell.pose_model import PoseModel
from cell.se3 import quat_wxyz_from_matrix, transform_from_quat_wxyz

__all__ = ["matrix_of", "pose_model"]


def pose_model(T: NDArray[np.float64]) -> PoseModel:
    """The message form of a 4×4 transform (position in m, scalar-first quaternion)."""
    p = T[:3, 3]
    return PoseModel.model_construct(
        position_m=(float(p[0]), float(p[1]), float(p[2])),
        quat_wxyz=quat_wxyz_from_matrix(T[:3, :3]),
    )


def matrix_of(pose: PoseModel) -> NDArray[np.float64]:
    """The 4×4 transform of a pose message."""
    return transform_from_quat_wxyz(pose.quat_wxyz, pose.position_m)
