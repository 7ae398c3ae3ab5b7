"""A continuous path of the simulated controller: MoveL through a polyline without stopping.

An NC program of many close points (seed 002, 3.3.4: 40 points) runs as successive MoveL
with zones, which a real controller blends at the programmed feed. `SimRobot.move_l`
queues zone motions without blending: each starts and ends at rest, so a 40-point
program would stop 40 times. `PathMotion` is the blended program instead: the polyline of
flange poses traversed at the feed through every point, its speed ramped up at the start
and down at the end (one trapezoid over the whole length), orientation slerped along each
segment. The points are passed exactly (no corner rounding: close points turn by small
angles, so the direction changes at the feed stay within the axes' acceleration). It is a
`LinearMotion`, so the interpolator, corrections and stops treat it as a MoveL.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.geometry import Pose
from cell.kinematics import Configuration, JointLimitError, SerialArm, UnreachableError
from devices.sim.motion import (
    MAX_PATH_SAMPLES,
    PATH_SAMPLE_M,
    SINGULAR_STEP_RAD,
    LinearMotion,
    Motion,
    Profile,
)

__all__ = ["PathMotion", "plan_path"]


class PathMotion(LinearMotion):
    """MoveL through every pose of a polyline (T_base_flange), s ∈ [0, 1] along its length."""

    kind = "MoveL"

    def __init__(
        self,
        poses: Sequence[NDArray[np.float64]],
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
        profile: Profile,
        zone_m: float,
        config: Configuration,
    ) -> None:
        T = np.array(poses, dtype=float)
        steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        Motion.__init__(
            self, Pose.from_matrix_unchecked(T[-1]), q_start, q_end, profile, zone_m, arc[-1]
        )
        self.config = config
        self.poses = T
        self._arc = arc
        turns = Rotation.from_matrix(np.transpose(T[:-1, :3, :3], (0, 2, 1)) @ T[1:, :3, :3])
        self._turns = turns.as_rotvec()
        self.angles_rad = np.linalg.norm(self._turns, axis=1)
        self.angle_rad = float(self.angles_rad.sum())

    @property
    def n_segments(self) -> int:
        return len(self.poses) - 1

    def pose_at(self, s: float) -> NDArray[np.float64]:
        """T_base_flange at path parameter s (fraction of the length) as a new 4×4 array."""
        at = min(max(s, 0.0), 1.0) * self.length_m
        k = min(int(np.searchsorted(self._arc, at, side="right")) - 1, self.n_segments - 1)
        k = max(k, 0)
        f = (at - self._arc[k]) / (self._arc[k + 1] - self._arc[k])
        T0, T1 = self.poses[k], self.poses[k + 1]
        T = np.eye(4)
        T[:3, 3] = T0[:3, 3] + f * (T1[:3, 3] - T0[:3, 3])
        T[:3, :3] = T0[:3, :3] @ Rotation.from_rotvec(f * self._turns[k]).as_matrix()
        return T


def plan_path(
    arm: SerialArm,
    q_start: NDArray[np.float64],
    targets: Sequence[Pose],
    speed_mps: float,
    rot_speed_rad_s: float,
    accel_mps2: float,
    max_speed_rad_s: NDArray[np.float64],
    max_accel_rad_s2: NDArray[np.float64],
    zone_m: float = 0.0,
) -> PathMotion:
    """Plan the polyline from the set-point ``q_start`` through ``targets``; raise before
    moving if any part of it cannot be done (as `devices.sim.motion.plan_move_l`)."""
    if not (math.isfinite(speed_mps) and speed_mps > 0.0):
        raise ValueError(f"path speed_mps must be a positive number, got {speed_mps}")
    if not (math.isfinite(accel_mps2) and accel_mps2 > 0.0):
        raise ValueError(f"path accel_mps2 must be a positive number, got {accel_mps2}")
    if len(targets) == 0:
        raise ValueError("a path needs at least one target")
    for target in targets:
        if not isinstance(target, Pose):
            raise TypeError(f"path targets must be Poses (T_base_flange), got {target!r}")
    T_start = arm.forward_matrix(q_start)
    poses = [T_start, *(target.matrix for target in targets)]
    for k in range(1, len(poses)):
        if np.linalg.norm(poses[k][:3, 3] - poses[k - 1][:3, 3]) <= 1e-6:
            raise ValueError(
                f"path point {k} is where point {k - 1} (or the start) is: a path moves the "
                "flange between consecutive points"
            )
    config = arm.configuration(q_start)
    probe = PathMotion(poses, q_start, q_start, Profile.empty(), zone_m, config)
    n = int(
        min(max(math.ceil(probe.length_m / PATH_SAMPLE_M), 2 * probe.n_segments), MAX_PATH_SAMPLES)
    )
    samples = np.unique(np.concatenate([np.linspace(0.0, 1.0, n + 1), probe._arc / probe.length_m]))
    q = q_start.copy()
    largest_rate = np.zeros(6)
    for s0, s1 in itertools.pairwise(samples):
        T = probe.pose_at(s1)
        q_next = arm.inverse_near(T, config, q)
        where = f"{100 * s1:.0f} % of the path, flange at {np.round(T[:3, 3], 4).tolist()} m"
        if q_next is None:
            raise UnreachableError(
                f"the path leaves the {arm.name}'s reach in configuration {config} at {where}"
            )
        if not arm.within_limits(q_next):
            try:
                arm.check_limits(q_next)
            except JointLimitError as exc:
                raise JointLimitError(f"path at {where}: {exc}") from None
        step = np.abs(q_next - q)
        if step.max() > SINGULAR_STEP_RAD:
            axis = int(np.argmax(step))
            raise UnreachableError(
                f"the path passes through a singularity at {where}: axis {axis + 1} would "
                f"turn {math.degrees(step[axis]):.1f}° at once"
            )
        largest_rate = np.maximum(largest_rate, step / (s1 - s0))
        q = q_next
    length = probe.length_m
    v_limits = [speed_mps / length]
    a_limits = [accel_mps2 / length]
    moving = largest_rate > 0
    if moving.any():
        v_limits.append(float(np.min(max_speed_rad_s[moving] / largest_rate[moving])))
        a_limits.append(float(np.min(max_accel_rad_s2[moving] / largest_rate[moving])))
    turning = probe.angles_rad > 0.0
    if turning.any():
        seg = np.diff(probe._arc)[turning] / length  # s-length of each turning segment
        v_limits.append(float(np.min(rot_speed_rad_s * seg / probe.angles_rad[turning])))
    profile = Profile.trapezoid(min(v_limits), min(a_limits))
    return PathMotion(poses, q_start, q, profile, zone_m, config)
