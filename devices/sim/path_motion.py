"""Continuous path motion of the simulated controller: a tool path at a feed, with an override.

A path motion follows a `cell.path.ToolPath` of the TCP (lines, arcs, circles, blended
polylines) at a programmed feed, as RAPID's MoveL/MoveC chains or KRL's LIN/CIRC with
$ADVANCE do: the tool stops only at the path's end and at corners the path does not blend.
Its time law is integrated tick by tick, so that the speed override (Bath sec. 9: automatic
speed control lowers it to 20 % on a large path error) takes effect within the robot's
acceleration while the path keeps its geometry. The speed along the path is limited by

- the feed, and the tool's reorientation speed;
- each axis's top speed, from |dq/ds| along the path (the path is sampled through the
  nominal inverse kinematics, in the configuration it starts in, before anything moves);
- the path acceleration and the centripetal acceleration v²/ρ on arcs;
- a stop at every corner, reached at the path acceleration (a backward pass).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from cell.kinematics import JointLimitError, SerialArm, UnreachableError
from cell.path import ToolPath
from cell.se3 import invert_transform
from devices.sim.motion import Motion, Profile

__all__ = ["PATH_GRID_M", "PathMotion", "plan_path"]

PATH_GRID_M = 0.001
"""Spacing of the speed limit along the path (1 mm)."""
IK_SAMPLE_M = 0.005
CREEP_MPS = 1e-4
"""Slowest speed into a stop: a corner or the end is passed at 0.1 mm/s (no Zeno stall)."""
SINGULAR_STEP_RAD = 0.2


class PathMotion(Motion):
    """A tool path at a feed, advanced one tick at a time by `advance`."""

    kind = "MovePath"

    def __init__(
        self,
        path: ToolPath,
        T_tcp_flange: NDArray[np.float64],
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
        speed_limit: NDArray[np.float64],
        accel_mps2: float,
        config: object,
        joints: NDArray[np.float64],
        joints_s: NDArray[np.float64],
    ) -> None:
        end = Pose.from_matrix_unchecked(path.end_pose @ T_tcp_flange)
        super().__init__(end, q_start, q_end, Profile.empty(), 0.0, path.length_m)
        self.path = path
        self.T_tcp_flange = T_tcp_flange
        self.config = config
        self.accel_mps2 = accel_mps2
        self.joints = joints
        """Axis angles along the path (nominal model), at ``joints_s``."""
        self.joints_s = joints_s
        self._limit = speed_limit
        self._grid = PATH_GRID_M
        self.s = 0.0
        self.speed = 0.0
        self.stopping = False
        self.finished = False

    def speed_limit(self, s: float) -> float:
        """Top speed at arc length s (m/s) at 100 % override."""
        x = min(max(s, 0.0), self.length_m) / self._grid
        i = min(int(x), len(self._limit) - 2)
        f = x - i
        return float((1.0 - f) * self._limit[i] + f * self._limit[i + 1])

    def advance(self, dt: float, override: float) -> float:
        """Move the set-point one tick along the path at ``override`` × the speed limit."""
        if self.finished:
            return self.s
        a = self.accel_mps2
        v = self.speed
        if self.stopping:
            v_new = max(0.0, v - a * dt)
            self.s = min(self.s + 0.5 * (v + v_new) * dt, self.length_m)
            self.speed = v_new
            self.finished = v_new == 0.0 or self.s >= self.length_m
            return self.s
        ahead = self.s + v * dt
        cap = override * self.speed_limit(ahead)
        v_new = min(max(cap, v - a * dt), v + a * dt, self.speed_limit(ahead))
        v_new = max(v_new, min(CREEP_MPS, self.speed_limit(ahead) + CREEP_MPS))
        s_new = self.s + 0.5 * (v + v_new) * dt
        if s_new >= self.length_m - CREEP_MPS * dt:
            s_new, v_new = self.length_m, 0.0
            self.finished = True
        self.s, self.speed = s_new, v_new
        return s_new

    def stop(self) -> None:
        """A controlled stop on the path at the path acceleration."""
        self.stopping = True

    def flange_at(self, s: float) -> NDArray[np.float64]:
        """T_base_flange of the programmed path at arc length s."""
        return self.path.pose(s) @ self.T_tcp_flange

    def remaining_m(self, s: float) -> float:
        return self.length_m - self.s


def plan_path(
    arm: SerialArm,
    q_start: NDArray[np.float64],
    path: ToolPath,
    T_flange_tcp: NDArray[np.float64],
    speed_mps: float,
    accel_mps2: float,
    rot_speed_rad_s: float,
    max_speed_rad_s: NDArray[np.float64],
    start_tolerance_m: float = 1e-4,
) -> PathMotion:
    """Plan a path motion from the set-point ``q_start``; raise before moving if it cannot be done.

    The TCP (``T_flange_tcp``) must stand at the path's start within ``start_tolerance_m``:
    the robot is moved there first (a MoveL or MoveJ), as a program approaches its path.
    """
    for name, value in (("speed_mps", speed_mps), ("accel_mps2", accel_mps2)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"path {name} must be a positive number, got {value}")
    T_tcp_flange = invert_transform(T_flange_tcp)
    T_start = arm.forward_matrix(q_start) @ T_flange_tcp
    gap = float(np.linalg.norm(T_start[:3, 3] - path.position(0.0)))
    if gap > start_tolerance_m:
        raise UnreachableError(
            f"the path starts {gap * 1e3:.3f} mm from where the tool stands "
            f"({np.round(T_start[:3, 3], 4).tolist()} m); move to the path's start first"
        )
    config = arm.configuration(q_start)
    n = max(2, math.ceil(path.length_m / IK_SAMPLE_M))
    s_samples = np.linspace(0.0, path.length_m, n + 1)
    joints = np.empty((n + 1, 6))
    q = q_start.copy()
    joints[0] = q
    for k in range(1, n + 1):
        s = float(s_samples[k])
        T = path.pose(s) @ T_tcp_flange
        q_next = arm.inverse_near(T, config, q)
        where = f"{s * 1e3:.0f} mm along the path, flange at {np.round(T[:3, 3], 4).tolist()} m"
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
        joints[k] = q = q_next
    rate = np.abs(np.diff(joints, axis=0)) / np.diff(s_samples)[:, None]  # |dq/ds| per span
    grid = np.arange(0.0, path.length_m + PATH_GRID_M, PATH_GRID_M)
    grid[-1] = min(grid[-1], path.length_m)
    span = np.minimum((grid / path.length_m * n).astype(int), n - 1)
    with np.errstate(divide="ignore"):
        joint_limit = np.min(max_speed_rad_s[None, :] / np.maximum(rate[span], 1e-12), axis=1)
    limit = np.full(len(grid), speed_mps)
    limit = np.minimum(limit, joint_limit)
    for i, s in enumerate(grid):
        curvature = path.curvature(float(s))
        if curvature > 0.0:
            limit[i] = min(limit[i], math.sqrt(accel_mps2 / curvature))
        turn = path.rotation_rate(float(s))
        if turn > 0.0:
            limit[i] = min(limit[i], rot_speed_rad_s / turn)
    for corner in path.corners():
        limit[round(corner / PATH_GRID_M)] = 0.0
    limit[-1] = 0.0
    for i in range(len(grid) - 2, -1, -1):  # decelerate into every stop
        step = grid[i + 1] - grid[i]
        limit[i] = min(limit[i], math.sqrt(limit[i + 1] ** 2 + 2.0 * accel_mps2 * step))
    return PathMotion(
        path,
        T_tcp_flange,
        q_start.copy(),
        joints[-1].copy(),
        limit,
        accel_mps2,
        config,
        joints,
        s_samples,
    )
