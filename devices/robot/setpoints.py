"""The set-point stream of a sensor-guided robot: motions and corrections, one cycle at a time.

Under RSI's sensor-guided motion (KRL ``RSI_MOVECORR``) and EGM's position guidance
(RAPID ``EGMRunPose``) the robot goes where the sensor says, every 4 ms: the driver is
the interpolator. `SetpointStream` is that interpolator, pure: no I/O, no clock, time
advances one cycle per `step`. It turns a MoveL (straight line, orientation slerped), a
MoveJ (straight in joint space, through the robot model) or a tool path (`cell.path`: lines
and arcs, blended, one time law over its length: `plan_path`) with a trapezoidal time law
into flange set-points, adds the real-time loop's cumulative `Correction` (Bath
5.1), scales time by its speed override (Bath 9), and bounds what each cycle may change.
A controlled stop decelerates along the path. Poses are T_base_flange (4×4, m).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cell.kinematics import Configuration, SerialArm
from cell.path import ToolPath
from devices.robot.driver import Correction, MotionKind

__all__ = [
    "Limits",
    "PathMotion",
    "SetpointStream",
    "TimeLaw",
    "compose",
    "offset_between",
    "rotation_vector",
    "rotvec_matrix",
]


@dataclass(frozen=True)
class Limits:
    """What the stream may change per cycle and in total (m, rad).

    ``step_*``: the set-point's change in one cycle (path and correction together).
    ``correction_*``: the real-time loop's cumulative correction.
    """

    step_m: float
    step_rad: float
    correction_m: float
    correction_rad: float

    def __post_init__(self) -> None:
        for name in ("step_m", "step_rad", "correction_m", "correction_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"limit {name} must be a positive number, got {value!r}")


def rotvec_matrix(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues: the rotation matrix of a rotation vector (rad)."""
    angle = math.sqrt(float(rotvec @ rotvec))
    if angle < 1e-15:
        return np.eye(3)
    k = rotvec / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def rotation_vector(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vector (rad) of a rotation matrix, exact for angles below π."""
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * math.sqrt(float(w @ w))
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    angle = math.atan2(s, c)
    if s < 1e-12:
        if c > 0.0:
            return 0.5 * w
        # a half turn: the axis from the symmetric part
        B = 0.5 * (R + np.eye(3))
        axis = B[int(np.argmax(np.diag(B)))]
        return math.pi * axis / np.linalg.norm(axis)
    return w * (angle / (2.0 * s))


def compose(
    T: NDArray[np.float64], translation_m: NDArray[np.float64], rotation_rad: NDArray[np.float64]
) -> NDArray[np.float64]:
    """T offset in base axes: position + translation, orientation turned about its origin."""
    out = T.copy()
    out[:3, 3] = T[:3, 3] + translation_m
    if rotation_rad.any():
        out[:3, :3] = rotvec_matrix(rotation_rad) @ T[:3, :3]
    return out


def offset_between(
    T_from: NDArray[np.float64], T_to: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The offset (translation, rotation vector) that `compose` turns T_from into T_to with."""
    return T_to[:3, 3] - T_from[:3, 3], rotation_vector(T_to[:3, :3] @ T_from[:3, :3].T)


class TimeLaw:
    """s(t) from 0 to 1 at rest at both ends: trapezoidal speed ≤ v (1/s), acceleration ≤ a.

    `stop` replaces the rest of it by a deceleration at ``a`` from where it is.
    """

    def __init__(self, v: float, a: float) -> None:
        if not (v > 0.0 and a > 0.0):
            raise ValueError(f"a time law needs v > 0 and a > 0, got {v}, {a}")
        if v * v / a >= 1.0:  # a triangle: never reaches v
            self.t_acc, self.v = math.sqrt(1.0 / a), math.sqrt(a)
            self.t_flat = 0.0
        else:
            self.t_acc, self.v = v / a, v
            self.t_flat = (1.0 - v * self.t_acc) / v
        self.a = a
        self.duration_s = 2.0 * self.t_acc + self.t_flat
        self._stop: tuple[float, float, float] | None = None  # (t, s, ṡ) where the stop began

    def _plain(self, t: float) -> tuple[float, float]:
        a, t_acc, v = self.a, self.t_acc, self.v
        if t <= 0.0:
            return 0.0, 0.0
        if t < t_acc:
            return 0.5 * a * t * t, a * t
        s_acc = 0.5 * a * t_acc * t_acc
        if t < t_acc + self.t_flat:
            return s_acc + v * (t - t_acc), v
        if t < self.duration_s:
            tau = self.duration_s - t
            return 1.0 - 0.5 * a * tau * tau, a * tau
        return 1.0, 0.0

    def at(self, t: float) -> tuple[float, float]:
        """(s, ṡ) at time t."""
        if self._stop is None:
            return self._plain(t)
        t0, s0, v0 = self._stop
        tau = min(max(t - t0, 0.0), v0 / self.a)
        return min(s0 + v0 * tau - 0.5 * self.a * tau * tau, 1.0), max(v0 - self.a * tau, 0.0)

    def stop(self, t: float) -> None:
        if self._stop is None:
            s, v = self._plain(t)
            self._stop = (t, s, v)

    @property
    def stopping(self) -> bool:
        return self._stop is not None

    def end_s(self) -> float:
        """Where s comes to rest (1, or short of it once stopped)."""
        if self._stop is None:
            return 1.0
        _, s0, v0 = self._stop
        return min(s0 + 0.5 * v0 * v0 / self.a, 1.0)

    def done(self, t: float) -> bool:
        if self._stop is None:
            return t >= self.duration_s
        t0, _, v0 = self._stop
        return t >= t0 + v0 / self.a


@dataclass
class Motion:
    """One motion under way: its path, its time law, and how it ended."""

    kind: MotionKind
    T_start: NDArray[np.float64]
    T_target: NDArray[np.float64]
    q_start: NDArray[np.float64] | None
    q_target: NDArray[np.float64] | None
    law: TimeLaw
    zone_m: float
    t_s: float = 0.0  # path time (advances by cycle × override)
    progress: float = 0.0
    arrived: bool = False  # the set-point reached its end (or the stop's)
    stop_code: str | None = None
    stop_reason: str | None = None
    _dp: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    _rv: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self._dp, self._rv = offset_between(self.T_start, self.T_target)

    def pose_at(self, s: float, arm: SerialArm) -> NDArray[np.float64]:
        if self.kind == "MoveJ":
            assert self.q_start is not None
            assert self.q_target is not None
            return arm.forward_matrix(self.q_start + s * (self.q_target - self.q_start))
        return compose(self.T_start, s * self._dp, s * self._rv)

    def remaining_m(self, s: float) -> float:
        return (1.0 - s) * float(np.linalg.norm(self.T_target[:3, 3] - self.T_start[:3, 3]))


@dataclass
class PathMotion(Motion):
    """A tool path (`cell.path.ToolPath`, the TCP in base) with the flange at
    ``T_tcp_flange`` from it; s ∈ [0, 1] along the path's length. One time law over the
    whole length: the speed does not drop where lines meet blended (the program of MoveL
    with zones a controller runs at the feed, seed 002 3.3.4) nor along an arc."""

    path: ToolPath | None = None
    T_tcp_flange: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def pose_at(self, s: float, arm: SerialArm) -> NDArray[np.float64]:
        assert self.path is not None
        at = min(max(s, 0.0), 1.0) * self.path.length_m
        return self.path.pose(at) @ self.T_tcp_flange

    def remaining_m(self, s: float) -> float:
        assert self.path is not None
        return (1.0 - s) * self.path.length_m


class SetpointStream:
    """The interpolator of a sensor-guided robot: one flange set-point per cycle.

    ``accel_mps2`` and ``rot_accel_rad_s2`` shape every time law; speeds are capped so
    that no path cycle exceeds 90 % of ``limits.step_*``. Not thread-safe: the driver
    holds its lock around every call.
    """

    def __init__(
        self,
        arm: SerialArm,
        cycle_s: float,
        limits: Limits,
        T_start: NDArray[np.float64],
        accel_mps2: float = 1.0,
        rot_accel_rad_s2: float = 2.0,
    ) -> None:
        self.arm = arm
        self.cycle_s = cycle_s
        self.limits = limits
        self.accel_mps2 = accel_mps2
        self.rot_accel_rad_s2 = rot_accel_rad_s2
        self.T_hold = T_start.copy()  # the set-point at rest, without the correction
        self.motion: Motion | None = None
        self.queued: Motion | None = None  # starts where a zone motion ends
        self.correction = Correction(np.zeros(3), np.zeros(3))
        self.sent = T_start.copy()  # the last set-point given out, correction included
        self.clamped_steps = 0
        self.clamped_corrections = 0
        self.max_joint_speed_rad_s = math.inf  # EGM's MaxSpeedDeviation, if the robot has one

    # -- commands ----------------------------------------------------------------------------------
    def plan(
        self,
        kind: MotionKind,
        T_target: NDArray[np.float64],
        speed_mps: float,
        speed_rad_s: float | None,
        zone_m: float | None,
        q_now: NDArray[np.float64],
        configuration: Configuration | None = None,
        near: NDArray[np.float64] | None = None,
    ) -> Motion:
        """A motion to ``T_target`` from the set-point at rest, or from the end of a zone
        motion under way (then `queue` it); raises `KinematicsError`.

        MoveJ solves the target with the model (in ``configuration`` and closest to
        ``near``, else to ``q_now``) and runs the axes on a straight line; MoveL keeps
        the flange on a straight line and checks reach along it.
        """
        if not (math.isfinite(speed_mps) and speed_mps > 0.0):
            raise ValueError(f"speed_mps must be > 0, got {speed_mps}")
        current = self.motion
        T0 = (current.T_target if current is not None else self.T_hold).copy()
        if current is not None and current.q_target is not None:
            q_now = current.q_target
        arm, limits = self.arm, self.limits
        cap_m = 0.9 * limits.step_m / self.cycle_s
        cap_rad = 0.9 * limits.step_rad / self.cycle_s
        from cell.geometry import Pose

        if kind == "MoveJ":
            q0 = q_now
            q1 = arm.inverse(
                Pose.from_matrix(T_target, "the MoveJ target"),
                config=configuration,
                near=near if near is not None else q0,
            )
            # the joint speed that moves a point at the arm's reach at about speed_mps
            reach = max(float(np.linalg.norm(arm.forward_matrix(np.zeros(6))[:3, 3])), 0.5)
            w = speed_rad_s if speed_rad_s is not None else speed_mps / reach
            w = min(w, self.max_joint_speed_rad_s)
            dq = float(np.abs(q1 - q0).max())
            samples = [arm.forward_matrix(q0 + f * (q1 - q0)) for f in np.linspace(0, 1, 33)]
            step_m = max(
                float(np.linalg.norm(b[:3, 3] - a[:3, 3])) for a, b in itertools.pairwise(samples)
            )
            length_m = 32 * step_m  # a bound on the flange's path length per unit s
            rates = [
                w / dq if dq > 0 else math.inf,
                cap_m / length_m if length_m > 0 else math.inf,
            ]
            T1 = arm.forward_matrix(q1)
            motion_q: tuple[NDArray[np.float64] | None, NDArray[np.float64] | None] = (q0, q1)
            accel = self.accel_mps2 / length_m if length_m > 0 else math.inf
        else:
            T1 = T_target.copy()
            dp, rv = offset_between(T0, T1)
            length, angle = float(np.linalg.norm(dp)), float(np.linalg.norm(rv))
            q_path = [q_now]
            for f in np.linspace(0.0, 1.0, 9)[1:]:  # reach along the line
                pose = Pose.from_matrix_unchecked(compose(T0, f * dp, f * rv))
                q_path.append(arm.inverse(pose, near=q_path[-1]))
            dq_ds = max(float(np.abs(b - a).max()) for a, b in itertools.pairwise(q_path)) * 8
            rot_speed = speed_rad_s if speed_rad_s is not None else math.radians(90.0)
            rates = [
                min(speed_mps, cap_m) / length if length > 0 else math.inf,
                min(rot_speed, cap_rad) / angle if angle > 0 else math.inf,
                self.max_joint_speed_rad_s / dq_ds if dq_ds > 0 else math.inf,
            ]
            accel = min(
                self.accel_mps2 / length if length > 0 else math.inf,
                self.rot_accel_rad_s2 / angle if angle > 0 else math.inf,
            )
            motion_q = (None, None)
        v = min(rates)
        if not math.isfinite(v):  # already there
            v, accel = 1e3, 1e6
        law = TimeLaw(v, accel if math.isfinite(accel) else 1e6)
        return Motion(kind, T0, T1, motion_q[0], motion_q[1], law, float(zone_m or 0.0))

    def plan_path(
        self,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        speed_mps: float,
        accel_mps2: float | None,
        q_now: NDArray[np.float64],
        start_tolerance_m: float = 1e-4,
    ) -> PathMotion:
        """The TCP along ``path`` (base) from the set-point at rest; raises `KinematicsError`
        or `ValueError` before anything moves.

        The TCP must stand at the path's start. One trapezoid over the whole length at
        ``speed_mps`` (capped by the cycle's step, the joints' speed, the reorientation
        along the path and, on arcs and fillets, v²/ρ ≤ the acceleration), ramped at
        ``accel_mps2`` (None: the stream's): the stream does not stop inside a path, so a
        corner where two lines meet unblended is refused (blend it with a zone).
        """
        from cell.geometry import Pose

        accel = self.accel_mps2 if accel_mps2 is None else accel_mps2
        if not (math.isfinite(speed_mps) and speed_mps > 0.0 and math.isfinite(accel)):
            raise ValueError(f"a path needs a finite speed_mps > 0, got {speed_mps}")
        if accel <= 0.0:
            raise ValueError(f"a path needs accel_mps2 > 0, got {accel}")
        if self.motion is not None:
            raise ValueError("a path starts from rest; stop or finish the motion under way")
        corners = path.corners()
        if corners:
            raise ValueError(
                f"the path turns a corner unblended {corners[0] * 1e3:.1f} mm along it; the "
                "set-point stream runs a path on one time law and does not stop inside it: "
                "blend its corners with a zone, or send the pieces as separate motions"
            )
        T_tcp_flange = np.linalg.inv(np.asarray(T_flange_tcp, dtype=float))
        start = path.start_pose @ T_tcp_flange
        gap = float(np.linalg.norm(start[:3, 3] - self.T_hold[:3, 3]))
        if gap > start_tolerance_m:
            raise ValueError(
                f"the path starts {gap * 1e3:.3f} mm from where the tool stands; move to the "
                "path's start first"
            )
        motion = PathMotion(
            "MoveL", self.T_hold.copy(), path.end_pose @ T_tcp_flange, None, None,
            TimeLaw(1.0, 1.0), 0.0, path=path, T_tcp_flange=T_tcp_flange,
        )  # fmt: skip
        length = path.length_m
        n = min(max(8 * len(path.segments), math.ceil(length / 0.005)), 4000)
        q_path = [q_now]
        for s in np.linspace(0.0, 1.0, n + 1)[1:]:  # reach along the path
            pose = Pose.from_matrix_unchecked(motion.pose_at(float(s), self.arm))
            q_path.append(self.arm.inverse(pose, near=q_path[-1]))
        dq_ds = max(float(np.abs(b - a).max()) for a, b in itertools.pairwise(q_path)) * n
        ends = np.cumsum([seg.length_m for seg in path.segments])
        middles = ends - 0.5 * np.array([seg.length_m for seg in path.segments])
        curvature = max(path.curvature(float(x)) for x in middles)  # each segment's own
        turn = max(path.rotation_rate(float(x)) for x in middles)
        cap_m = 0.9 * self.limits.step_m / self.cycle_s
        cap_rad = 0.9 * self.limits.step_rad / self.cycle_s
        v = min(
            speed_mps,
            cap_m,
            math.sqrt(accel / curvature) if curvature > 0.0 else math.inf,
            cap_rad / turn if turn > 0.0 else math.inf,
        )
        rate = self.max_joint_speed_rad_s / dq_ds if dq_ds > 0 else math.inf
        motion.law = TimeLaw(min(v / length, rate), accel / length)
        return motion

    def start(self, motion: Motion) -> None:
        self.motion = motion

    def can_queue(self) -> bool:
        """A zone motion under way within its zone, with nothing queued behind it."""
        motion = self.motion
        return (
            motion is not None
            and self.queued is None
            and not motion.law.stopping
            and self.within_zone(motion)
        )

    def queue(self, motion: Motion) -> None:
        self.queued = motion

    def stop(self, code: str, reason: str) -> None:
        """A controlled stop on the path (nothing happens at rest)."""
        queued, self.queued = self.queued, None
        if queued is not None and queued.stop_code is None:
            queued.stop_code, queued.stop_reason = code, reason
            queued.arrived = True
        motion = self.motion
        if motion is None or motion.law.stopping:
            return
        motion.law.stop(motion.t_s)
        if motion.stop_code is None:
            motion.stop_code, motion.stop_reason = code, reason

    def set_correction(self, correction: Correction) -> None:
        """The real-time loop's cumulative correction, clamped to its total limits."""
        t = np.asarray(correction.translation_m, dtype=float).reshape(3)
        r = np.asarray(correction.rotation_rad, dtype=float).reshape(3)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise ValueError("a correction must be finite")
        norm_t, norm_r = float(np.linalg.norm(t)), float(np.linalg.norm(r))
        limits = self.limits
        if norm_t > limits.correction_m or norm_r > limits.correction_rad:
            self.clamped_corrections += 1
            if norm_t > limits.correction_m:
                t = t * (limits.correction_m / norm_t)
            if norm_r > limits.correction_rad:
                r = r * (limits.correction_rad / norm_r)
        override = correction.override
        if not (math.isfinite(override) and 0.0 < override <= 1.0):
            override = min(max(override, 1e-3), 1.0) if math.isfinite(override) else 1.0
        self.correction = Correction(t, r, override)

    # -- the cycle ---------------------------------------------------------------------------------
    def step(self) -> NDArray[np.float64]:
        """The next cycle's set-point (correction included), bounded by ``limits.step_*``."""
        motion = self.motion
        if motion is not None:
            motion.t_s += self.cycle_s * self.correction.override
            s, _ = motion.law.at(motion.t_s)
            motion.progress = s
            T_path = motion.pose_at(s, self.arm)
            if motion.law.done(motion.t_s):
                motion.arrived = True
                self.T_hold = T_path
                self.motion, self.queued = self.queued, None
        else:
            T_path = self.T_hold
        c = self.correction
        desired = compose(T_path, c.translation_m, c.rotation_rad)
        dp, rv = offset_between(self.sent, desired)
        length, angle = float(np.linalg.norm(dp)), float(np.linalg.norm(rv))
        limits = self.limits
        if length > limits.step_m or angle > limits.step_rad:
            self.clamped_steps += 1
            scale = min(
                limits.step_m / length if length else 1.0,
                limits.step_rad / angle if angle else 1.0,
            )
            desired = compose(self.sent, dp * scale, rv * scale)
        self.sent = desired
        return desired

    @property
    def moving(self) -> bool:
        return self.motion is not None

    def within_zone(self, motion: Motion) -> bool:
        return motion.zone_m > 0.0 and motion.remaining_m(motion.progress) <= motion.zone_m
