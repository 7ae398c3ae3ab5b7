"""Motion planning of the simulated controller: MoveL and MoveJ on the 4 ms interpolation tick.

A motion is a geometric path (a straight line with slerped orientation for
MoveL, a straight line in joint space for MoveJ) and a time law s(t) from 0 to
1: a trapezoidal velocity profile that respects the speed and acceleration
limits, which a controlled stop replaces by a deceleration ramp. A MoveL is
checked over its whole length before it starts: every point reachable in the
configuration it starts in, within the joint limits and away from
singularities (the arm would flip), as the S4 controller refuses such a move.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.geometry import Pose
from cell.kinematics import Configuration, JointLimitError, SerialArm, UnreachableError

__all__ = ["JointMotion", "LinearMotion", "Motion", "Profile", "plan_move_j", "plan_move_l"]

PATH_SAMPLE_M = 0.005
PATH_SAMPLE_RAD = 0.01
MAX_PATH_SAMPLES = 4000
SINGULAR_STEP_RAD = 0.2
"""A joint turning more than this between path samples 5 mm apart means the path crosses a
singularity; on a regular path the axes turn well under 0.01 rad per sample."""


@dataclass(frozen=True)
class _Segment:
    t0: float
    s0: float
    v0: float
    a: float


class Profile:
    """The time law s(t): piecewise-constant acceleration from s = 0 at rest to s_end at rest."""

    def __init__(self, segments: list[_Segment], end_time_s: float, a_max: float) -> None:
        self._segments = segments
        self._starts = [seg.t0 for seg in segments]
        self.duration_s = end_time_s
        self.a_max = a_max
        self.end_s, _ = self._evaluate(end_time_s)

    @classmethod
    def trapezoid(cls, v_max: float, a_max: float) -> Profile:
        """From 0 to 1 at speed ≤ v_max (1/s) and acceleration ≤ a_max (1/s²)."""
        if not (v_max > 0.0 and a_max > 0.0):
            raise ValueError(f"profile needs v_max > 0 and a_max > 0, got {v_max}, {a_max}")
        if v_max * v_max / a_max >= 1.0:  # never reaches v_max: triangle
            t_acc = math.sqrt(1.0 / a_max)
            v_peak = a_max * t_acc
            segments = [_Segment(0.0, 0.0, 0.0, a_max), _Segment(t_acc, 0.5, v_peak, -a_max)]
            return cls(segments, 2.0 * t_acc, a_max)
        t_acc = v_max / a_max
        s_acc = 0.5 * v_max * t_acc
        t_flat = (1.0 - 2.0 * s_acc) / v_max
        segments = [
            _Segment(0.0, 0.0, 0.0, a_max),
            _Segment(t_acc, s_acc, v_max, 0.0),
            _Segment(t_acc + t_flat, 1.0 - s_acc, v_max, -a_max),
        ]
        return cls(segments, 2.0 * t_acc + t_flat, a_max)

    @classmethod
    def empty(cls) -> Profile:
        return cls([_Segment(0.0, 1.0, 0.0, 0.0)], 0.0, 1.0)

    def _evaluate(self, t: float) -> tuple[float, float]:
        seg = self._segments[max(bisect.bisect_right(self._starts, t) - 1, 0)]
        dt = t - seg.t0
        return seg.s0 + seg.v0 * dt + 0.5 * seg.a * dt * dt, seg.v0 + seg.a * dt

    def at(self, t: float) -> tuple[float, float]:
        """(s, ṡ) at time t since the start; (end, 0) from the end on."""
        if t >= self.duration_s:
            return self.end_s, 0.0
        return self._evaluate(max(t, 0.0))

    def stopped_at(self, t: float) -> Profile:
        """This profile until t, then the fastest stop at its own deceleration."""
        if t >= self.duration_s:
            return self
        s, v = self.at(t)
        segments = [seg for seg in self._segments if seg.t0 < t]
        segments.append(_Segment(t, s, v, -self.a_max))
        return Profile(segments, t + v / self.a_max, self.a_max)


class Motion:
    """One planned motion: a path in s ∈ [0, 1] and its profile."""

    kind: Literal["MoveL", "MoveJ", "MovePath"]

    def __init__(
        self,
        target: Pose,
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
        profile: Profile,
        zone_m: float,
        length_m: float,
    ) -> None:
        self.target = target
        self.q_start = q_start
        self.q_end = q_end
        self.profile = profile
        self.zone_m = zone_m
        self.length_m = length_m
        self.replan: Callable[[NDArray[np.float64]], Motion] | None = None
        """The same command planned from another start (set by the commander)."""

    def remaining_m(self, s: float) -> float:
        """Distance left to the target along the path (chord-scaled for MoveJ)."""
        return (1.0 - s) * self.length_m


class JointMotion(Motion):
    """MoveJ: all axes start and arrive together (synchronised joint interpolation)."""

    kind = "MoveJ"

    def joints_at(self, s: float) -> NDArray[np.float64]:
        return self.q_start + s * (self.q_end - self.q_start)


class LinearMotion(Motion):
    """MoveL: the flange on a straight line, its orientation slerped (thesis eq. 3.21)."""

    kind = "MoveL"

    def __init__(
        self,
        target: Pose,
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
        profile: Profile,
        zone_m: float,
        T_start: NDArray[np.float64],
        config: Configuration,
    ) -> None:
        T_end = target.matrix
        super().__init__(
            target,
            q_start,
            q_end,
            profile,
            zone_m,
            float(np.linalg.norm(T_end[:3, 3] - T_start[:3, 3])),
        )
        self.config = config
        self._p0 = T_start[:3, 3].copy()
        self._dp = T_end[:3, 3] - self._p0
        self._R0 = T_start[:3, :3].copy()
        rotvec = Rotation.from_matrix(self._R0.T @ T_end[:3, :3]).as_rotvec()
        self.angle_rad = float(np.linalg.norm(rotvec))
        k = rotvec / self.angle_rad if self.angle_rad > 0.0 else np.zeros(3)
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        # Rodrigues: R0·exp(φK) = R0 + sin φ·R0K + (1 − cos φ)·R0K².
        self._R0K = self._R0 @ K
        self._R0K2 = self._R0K @ K
        self._T = np.eye(4)

    def pose_at(self, s: float) -> NDArray[np.float64]:
        """T_base_flange at path parameter s as a 4×4 array (a new array)."""
        angle = s * self.angle_rad
        T = self._T.copy()
        T[:3, 3] = self._p0 + s * self._dp
        T[:3, :3] = self._R0 + math.sin(angle) * self._R0K + (1.0 - math.cos(angle)) * self._R0K2
        return T


def plan_move_l(
    arm: SerialArm,
    q_start: NDArray[np.float64],
    target: Pose,
    speed_mps: float,
    rot_speed_rad_s: float,
    accel_mps2: float,
    rot_accel_rad_s2: float,
    max_speed_rad_s: NDArray[np.float64],
    max_accel_rad_s2: NDArray[np.float64],
    zone_m: float = 0.0,
) -> LinearMotion:
    """Plan a MoveL from the set-point ``q_start``; raise before moving if it cannot be done.

    The path keeps the configuration it starts in (RAPID ConfL\\Off, as the
    thesis's program runs). The profile is slowed where the axes would
    exceed their speed or acceleration limits along the path.
    """
    _check_speed(speed_mps, "MoveL speed_mps")
    _check_speed(rot_speed_rad_s, "MoveL rot_speed_rad_s")
    T_start = arm.forward_matrix(q_start)
    config = arm.configuration(q_start)
    probe = LinearMotion(target, q_start, q_start, Profile.empty(), zone_m, T_start, config)
    n = int(
        min(
            max(
                math.ceil(probe.length_m / PATH_SAMPLE_M),
                math.ceil(probe.angle_rad / PATH_SAMPLE_RAD),
                2,
            ),
            MAX_PATH_SAMPLES,
        )
    )
    q = q_start.copy()
    largest_step = np.zeros(6)
    for k in range(1, n + 1):
        s = k / n
        T = probe.pose_at(s)
        q_next = arm.inverse_near(T, config, q)
        where = f"{100 * s:.0f} % of the way, flange at {np.round(T[:3, 3], 4).tolist()} m"
        if q_next is None:
            raise UnreachableError(
                f"MoveL to {target}: the straight line leaves the {arm.name}'s reach in "
                f"configuration {config} at {where}; use MoveJ or an intermediate point"
            )
        if not arm.within_limits(q_next):
            try:
                arm.check_limits(q_next)
            except JointLimitError as exc:
                raise JointLimitError(f"MoveL to {target}, at {where}: {exc}") from None
        step = np.abs(q_next - q)
        if step.max() > SINGULAR_STEP_RAD:
            axis = int(np.argmax(step))
            raise UnreachableError(
                f"MoveL to {target} passes through a singularity at {where}: axis {axis + 1} "
                f"would turn {math.degrees(step[axis]):.1f}° at once; use MoveJ or another "
                "orientation"
            )
        largest_step = np.maximum(largest_step, step)
        q = q_next
    rate = largest_step * n  # max |dq/ds| per axis, rad per unit s
    v_limits = [max_speed_rad_s[rate > 0] / rate[rate > 0]] if rate.any() else []
    a_limits = [max_accel_rad_s2[rate > 0] / rate[rate > 0]] if rate.any() else []
    if probe.length_m > 0.0:
        v_limits.append(np.array([speed_mps / probe.length_m]))
        a_limits.append(np.array([accel_mps2 / probe.length_m]))
    if probe.angle_rad > 0.0:
        v_limits.append(np.array([rot_speed_rad_s / probe.angle_rad]))
        a_limits.append(np.array([rot_accel_rad_s2 / probe.angle_rad]))
    if not v_limits:
        profile = Profile.empty()
    else:
        profile = Profile.trapezoid(
            float(min(v.min() for v in v_limits)), float(min(a.min() for a in a_limits))
        )
    return LinearMotion(target, q_start, q, profile, zone_m, T_start, config)


def plan_move_j(
    arm: SerialArm,
    q_start: NDArray[np.float64],
    q_target: NDArray[np.float64],
    target: Pose,
    speed_fraction: float,
    max_speed_rad_s: NDArray[np.float64],
    max_accel_rad_s2: NDArray[np.float64],
    zone_m: float = 0.0,
) -> JointMotion:
    """Plan a MoveJ: synchronised axes, the slowest at ``speed_fraction`` of its top speed."""
    if not 0.0 < speed_fraction <= 1.0:
        raise ValueError(f"MoveJ speed_fraction must be in (0, 1], got {speed_fraction}")
    arm.check_limits(q_target)
    delta = np.abs(q_target - q_start)
    moving = delta > 0.0
    if not moving.any():
        profile = Profile.empty()
    else:
        v = float(np.min(speed_fraction * max_speed_rad_s[moving] / delta[moving]))
        a = float(np.min(max_accel_rad_s2[moving] / delta[moving]))
        profile = Profile.trapezoid(v, a)
    chord = float(
        np.linalg.norm(arm.forward_matrix(q_target)[:3, 3] - arm.forward_matrix(q_start)[:3, 3])
    )
    return JointMotion(target, q_start.copy(), q_target.copy(), profile, zone_m, chord)


def _check_speed(value: float, name: str) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive number, got {value}")
