"""Real-time path compensation: the Bath seed's 4 ms loop as a pure law (seed sec. 5, 9).

Every robot cycle (4 ms) the robot reports the pose it is programmed to be at; the law
compares the robot's estimate of the SMR (or reflector) position with the tracker's latest
measurements of it, transformed into the robot base frame (seed 5.1, fig. 9), and returns
the cumulative set-point offset to command. Its parts:

- the **error** of each new measurement B against the robot's estimate A *at the instant
  the measurement was taken*: the law keeps the last few cycles' estimates and looks the
  measurement's time stamp up among them, so a sample 3 ms old is compared with where the
  robot meant to be 3 ms ago (the measurement's age accounted for);
- **position error** b = A − B, or the **path error** b′ = C − B of seed eqs. 8-13: B
  projected onto the robot's motion vector a = A_n − A_{n−1} of the cycle it falls in,
  s = (B − A_{n−1})·a / ‖a‖², clamped to 0 < s < 1, C = A_{n−1} + s·a, so that jitter
  between the two clocks along the direction of motion does not enter the loop; below the
  1 mm/s cut-in the law falls back to position error (eq. 11 divides by ‖a‖²);
- a **dead band** (20 µm): a smaller error commands nothing, so tracker noise does not
  enter the loop (seed 5.1); optionally with hysteresis, correcting until the error is
  below ``release_m`` once it has crossed the band, so that the loop does not ride at the
  band's edge (beyond the seed);
- **PD gains and saturation** on the correction vector; the corrections are offsets of the
  set-point and they **accumulate**, so the whole behaves as PI control (seed 5.1). The
  total offset is bounded too;
- **automatic speed control** (seed 9): the speed override falls at once to 1 − gain·‖b‖
  (the seed's gain of 1000, in % per mm: 100 µm of error takes all the speed, clamped to
  20 %) and ramps back up by 0.25 % per 4 ms cycle;
- a **stale measurement** (beam broken, tracker agent lost) holds the last correction after
  ``hold_after_s`` and asks for a stop after ``stop_after_s`` (as RSI stops a path when the
  sensor stops answering);
- with a 6DOF tracker, the orientation too (beyond the seed, which had a 3DOF tracker): the
  rotation error between the estimated and the measured reflector orientation, with its own
  dead band, gains and saturation, the correction turning about the controlled point;
- an optional **feed-forward** offset (`cell.reversal`: predicted joint reversals) added on
  top of the feedback correction, never accumulated.

Pure: no clocks, no I/O. Times are whatever clock the robot's cycles and the tracker's
samples share (``time.monotonic`` on one host); the law only compares them. The hot path
works on plain floats and small numpy arrays (tens of µs a cycle).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "Cycle",
    "CycleOutput",
    "LoopState",
    "Measurement",
    "PathCompensation",
    "RealtimeConfig",
    "align",
    "path_error",
    "speed_override",
]

CYCLE_S = 0.004
"""The robot's interpolation and sensor cycle (seed 5.1: every 4 ms)."""
HISTORY_S = 0.25
"""How far back the robot's estimates are kept to meet a late measurement."""


class RealtimeConfig(BaseModel):
    """Gains, limits and switches of the real-time loop; SI units, per 4 ms cycle."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    mode: Literal["position", "path"] = Field(
        "path", description="position error b = A − B, or the path error of seed eqs. 8-13"
    )
    dead_band_m: float = Field(20e-6, ge=0.0, le=0.01, description="seed 5.1: 20 µm")
    release_m: float | None = Field(
        None,
        ge=0.0,
        le=0.01,
        description="once above the dead band, correct until the error is below this "
        "(hysteresis); None: the dead band itself, as the seed",
    )
    kp: float = Field(0.15, ge=0.0, lt=2.0, description="share of each error added per update")
    kd: float = Field(0.05, ge=0.0, lt=2.0, description="derivative gain on the error change")
    max_step_m: float = Field(
        50e-6, gt=0.0, le=1.0, description="saturation of one update's increment"
    )
    max_correction_m: float = Field(3e-3, gt=0.0, le=1.0, description="bound of the total offset")
    cut_in_speed_mps: float = Field(
        1e-3, ge=0.0, le=10.0, description="below it, position error (seed 5.2: 1 mm/s)"
    )
    rotation: bool = Field(False, description="correct the orientation too (6DOF tracker)")
    dead_band_rad: float = Field(20e-6, ge=0.0, le=0.1)
    kp_rotation: float = Field(0.2, ge=0.0, lt=2.0)
    kd_rotation: float = Field(0.0, ge=0.0, lt=2.0)
    max_step_rad: float = Field(50e-6, gt=0.0, le=1.0)
    max_correction_rad: float = Field(5e-3, gt=0.0, le=1.0)
    asc: bool = Field(False, description="automatic speed control (seed 9)")
    asc_gain_per_m: float = Field(
        1e4,
        ge=0.0,
        le=1e7,
        description="seed 9's gain of 1000 (% per mm): 100 µm of error takes 100 % off the speed",
    )
    asc_min_override: float = Field(0.2, gt=0.0, le=1.0, description="seed 9: 20 %")
    asc_ramp_per_cycle: float = Field(0.0025, gt=0.0, le=1.0, description="seed 9: 0.25 %")
    hold_after_s: float = Field(0.02, gt=0.0, le=10.0, description="no new measurement: hold")
    stop_after_s: float = Field(
        0.1, gt=0.0, le=60.0, description="no new measurement: stop the path"
    )
    max_clock_skew_s: float = Field(
        0.002,
        ge=0.0,
        le=1.0,
        description="a measurement stamped this far after the newest cycle is "
        "taken as of that cycle; further ahead it is refused (the clocks disagree)",
    )


class LoopState(StrEnum):
    """What the loop did this cycle."""

    WAITING = "waiting"  # no measurement yet: nothing commanded
    ACTIVE = "active"  # fed by fresh measurements
    HOLD = "hold"  # the last measurement is stale: the correction is held
    STOP = "stop"  # stale for too long: the path must stop (latched until `reset`)


@dataclass(frozen=True)
class Cycle:
    """One robot cycle: its instant and the programmed pose of the flange, in base.

    ``T_base_flange_planned`` is the set-point the program asks for, *without* the loop's
    offset (RSI's RSol less the correction, EGM's planned pose); the law compares its
    measurements with where the program meant the robot to be.
    """

    t_s: float
    T_base_flange_planned: NDArray[np.float64]
    feed_forward_m: NDArray[np.float64] | None = None
    feed_forward_rad: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class Measurement:
    """A tracker sample of the SMR or reflector in the tracker frame (world), at ``t_s``."""

    t_s: float
    position_m: NDArray[np.float64]
    rotation: NDArray[np.float64] | None = None  # 3×3 T_world_reflector rotation (6DOF)


@dataclass(frozen=True)
class CycleOutput:
    """What to command this cycle and why (the loop's published state draws on it)."""

    state: LoopState
    translation_m: NDArray[np.float64]
    """Cumulative offset of the flange position in base, feed-forward included."""
    rotation_rad: NDArray[np.float64]
    """Cumulative rotation of the flange about its own point, base axes (rotation vector)."""
    override: float
    error_m: NDArray[np.float64]
    """The error the loop acted on (path or position error, base axes); zeros if none."""
    error_rotation_rad: float
    path_mode: bool
    """Whether this cycle's error was the path error (False: position error, below cut-in)."""
    measurements: int
    """New measurements used this cycle."""
    age_s: float
    """Age of the newest measurement at this cycle (inf before the first)."""
    in_dead_band: bool
    saturated: bool
    rejected: int = 0
    """Measurements dropped this cycle (time stamps the robot's history cannot place)."""
    feed_forward_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


# -- the geometry of one measurement, as pure functions ---------------------------------------
def path_error(
    a_previous: NDArray[np.float64], a_now: NDArray[np.float64], measured: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """The path error b′ = C − B of seed eqs. 8-13 and the clamped s (0 ≤ s ≤ 1).

    a = A_n − A_{n−1} (eq. 9), c = B − A_{n−1} (eq. 12), s = c·a / ‖a‖² (eq. 11) clamped,
    C = A_{n−1} + s·a (eq. 10), b′ = C − B (eq. 13). ``a`` must not be zero.
    """
    a = a_now - a_previous
    aa = float(a @ a)
    if aa <= 0.0:
        raise ValueError("the path error needs a motion vector: A_n equals A_(n-1)")
    s = float((measured - a_previous) @ a) / aa
    s = min(1.0, max(0.0, s))
    return a_previous + s * a - measured, s


def align(times: NDArray[np.float64], t: float) -> tuple[int, float] | None:
    """The cycle interval holding ``t``: (n, f) with times[n−1] ≤ t ≤ times[n] and the fraction
    f of the way; None when t lies before the oldest cycle kept. ``times`` ascend."""
    if len(times) < 2 or t < times[0]:
        return None
    n = int(np.searchsorted(times, t, side="left"))
    n = min(max(n, 1), len(times) - 1)
    span = times[n] - times[n - 1]
    f = 1.0 if span <= 0.0 else min(1.0, max(0.0, (t - times[n - 1]) / span))
    return n, f


def speed_override(previous: float, error_m: float, config: RealtimeConfig) -> float:
    """Seed 9: the override drops at once to 1 − gain·error (≥ the lower limit) and ramps
    back up by ``asc_ramp_per_cycle`` per cycle."""
    target = min(1.0, max(config.asc_min_override, 1.0 - config.asc_gain_per_m * error_m))
    if target < previous:
        return target
    return min(target, previous + config.asc_ramp_per_cycle)


def _norm(v: NDArray[np.float64]) -> float:
    return math.sqrt(float(v @ v))


def _clamp(v: NDArray[np.float64], limit: float) -> tuple[NDArray[np.float64], bool]:
    n = _norm(v)
    if n > limit:
        return v * (limit / n), True
    return v, False


def _exp(w: NDArray[np.float64]) -> NDArray[np.float64]:
    theta = _norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def _log(R: NDArray[np.float64]) -> NDArray[np.float64]:
    cos = max(-1.0, min(1.0, 0.5 * (float(R[0, 0] + R[1, 1] + R[2, 2]) - 1.0)))
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin = _norm(w)
    theta = math.atan2(sin, cos)
    if sin < 1e-12:
        return np.zeros(3)
    return w * (theta / sin)


class PathCompensation:
    """The real-time loop: feed it measurements with `observe` and step it once per cycle.

    ``T_base_world`` takes tracker measurements into the robot base (the inverse of the
    calibrated T_world_base); ``T_flange_target`` is where the SMR or reflector sits on the
    flange (its calibrated offset), so that the robot's estimate of it is
    T_base_flange · T_flange_target (seed sec. 4).
    """

    def __init__(
        self,
        config: RealtimeConfig,
        T_base_world: ArrayLike,
        T_flange_target: ArrayLike,
    ) -> None:
        self.config = config
        T_bw = np.asarray(T_base_world, dtype=float)
        T_ft = np.asarray(T_flange_target, dtype=float)
        if T_bw.shape != (4, 4) or T_ft.shape != (4, 4):
            raise ValueError("T_base_world and T_flange_target must be 4×4 transforms")
        self._R_bw, self._p_bw = T_bw[:3, :3].copy(), T_bw[:3, 3].copy()
        self._R_ft, self._p_ft = T_ft[:3, :3].copy(), T_ft[:3, 3].copy()
        keep = math.ceil(HISTORY_S / CYCLE_S) + 2
        self._times: deque[float] = deque(maxlen=keep)
        self._targets: deque[NDArray[np.float64]] = deque(maxlen=keep)
        self._rotations: deque[NDArray[np.float64]] = deque(maxlen=keep)
        self._levers: deque[NDArray[np.float64]] = deque(maxlen=keep)
        self._pending: list[Measurement] = []
        self.reset()

    def reset(self) -> None:
        """Back to no correction and no measurement (a new path; after a stop)."""
        self._translation = np.zeros(3)  # at the controlled point
        self._rotation = np.eye(3)
        self._override = 1.0
        self._previous_error: NDArray[np.float64] | None = None
        self._engaged = False
        self._previous_rotation_error: NDArray[np.float64] | None = None
        self._latest_t = -math.inf
        self._state = LoopState.WAITING
        self._times.clear()
        self._targets.clear()
        self._rotations.clear()
        self._levers.clear()
        self._pending.clear()

    @property
    def state(self) -> LoopState:
        return self._state

    @property
    def override(self) -> float:
        return self._override

    def observe(self, measurement: Measurement) -> None:
        """A new tracker measurement; it is used at the next `step`."""
        self._pending.append(measurement)

    def estimate(self, T_base_flange: NDArray[np.float64]) -> NDArray[np.float64]:
        """The robot's estimate of the target (SMR) position in base for a flange pose."""
        return T_base_flange[:3, :3] @ self._p_ft + T_base_flange[:3, 3]

    # -- the cycle -----------------------------------------------------------------------------
    def step(self, cycle: Cycle) -> CycleOutput:
        cfg = self.config
        T = cycle.T_base_flange_planned
        R_flange = T[:3, :3]
        lever = R_flange @ self._p_ft
        if self._times and cycle.t_s <= self._times[-1]:
            raise ValueError(
                f"cycle time went backwards or repeated: {cycle.t_s} after {self._times[-1]}"
            )
        self._times.append(cycle.t_s)
        self._targets.append(lever + T[:3, 3])
        self._levers.append(lever)
        self._rotations.append(R_flange @ self._R_ft)

        errors, rotation_errors, path_flags, rejected = self._errors(cycle.t_s)
        age = cycle.t_s - self._latest_t
        error = np.zeros(3)
        rotation_error = np.zeros(3)
        in_band = saturated = False
        path_mode = False
        if self._state is LoopState.STOP:
            pass
        elif errors:
            self._state = LoopState.ACTIVE
            error = np.mean(errors, axis=0)
            path_mode = all(path_flags)
            in_band, saturated = self._update_translation(error)
            if rotation_errors:
                rotation_error = np.mean(rotation_errors, axis=0)
                in_band_r, saturated_r = self._update_rotation(rotation_error)
                in_band, saturated = in_band and in_band_r, saturated or saturated_r
        elif self._state is not LoopState.WAITING:
            if age > cfg.stop_after_s:
                self._state = LoopState.STOP
            elif age > cfg.hold_after_s:
                self._state = LoopState.HOLD
        if cfg.asc and self._state is LoopState.ACTIVE:
            self._override = speed_override(self._override, _norm(error), cfg)
        elif cfg.asc and self._state is LoopState.HOLD:
            self._override = self._override  # hold the speed with the correction
        translation, rotation = self._flange_offset(lever)
        ff = np.zeros(3)
        if cycle.feed_forward_m is not None:
            ff = np.asarray(cycle.feed_forward_m, dtype=float)
            translation = translation + ff
        if cycle.feed_forward_rad is not None:
            rotation = rotation + np.asarray(cycle.feed_forward_rad, dtype=float)
        return CycleOutput(
            state=self._state,
            translation_m=translation,
            rotation_rad=rotation,
            override=self._override,
            error_m=error,
            error_rotation_rad=_norm(rotation_error),
            path_mode=path_mode,
            measurements=len(errors),
            age_s=age,
            in_dead_band=in_band,
            saturated=saturated,
            rejected=rejected,
            feed_forward_m=ff,
        )

    def _errors(
        self, t_now: float
    ) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]], list[bool], int]:
        """The error of every pending measurement against the estimate at its instant."""
        cfg = self.config
        pending, self._pending = self._pending, []
        if not pending:
            return [], [], [], 0
        times = np.fromiter(self._times, dtype=float)
        errors, rotation_errors, flags = [], [], []
        rejected = 0
        for m in sorted(pending, key=lambda m: m.t_s):
            t = m.t_s
            if t > t_now + cfg.max_clock_skew_s or t <= self._latest_t:
                rejected += 1  # from the future (clocks disagree) or not newer: drop it
                continue
            where = align(times, min(t, t_now))
            if where is None:
                rejected += 1  # older than the history kept
                continue
            n, f = where
            a0, a1 = self._targets[n - 1], self._targets[n]
            B = self._R_bw @ np.asarray(m.position_m, dtype=float) + self._p_bw
            dt = times[n] - times[n - 1]
            speed = _norm(a1 - a0) / dt if dt > 0.0 else 0.0
            if cfg.mode == "path" and speed >= cfg.cut_in_speed_mps and speed > 0.0:
                error, _ = path_error(a0, a1, B)
                flags.append(True)
            else:
                error = a0 + f * (a1 - a0) - B
                flags.append(False)
            errors.append(error)
            self._latest_t = t
            if cfg.rotation and m.rotation is not None:
                R_est = self._rotations[n] if f >= 0.5 else self._rotations[n - 1]
                R_meas = self._R_bw @ np.asarray(m.rotation, dtype=float)
                rotation_errors.append(_log(R_est @ R_meas.T))
        return errors, rotation_errors, flags, rejected

    def _update_translation(self, error: NDArray[np.float64]) -> tuple[bool, bool]:
        cfg = self.config
        previous = self._previous_error
        self._previous_error = error
        release = cfg.dead_band_m if cfg.release_m is None else min(cfg.release_m, cfg.dead_band_m)
        if _norm(error) <= (release if self._engaged else cfg.dead_band_m):
            self._engaged = False
            return True, False
        self._engaged = True
        step = cfg.kp * error
        if previous is not None and cfg.kd > 0.0:
            step = step + cfg.kd * (error - previous)
        step, saturated = _clamp(step, cfg.max_step_m)
        total, bounded = _clamp(self._translation + step, cfg.max_correction_m)
        self._translation = total
        return False, saturated or bounded

    def _update_rotation(self, error: NDArray[np.float64]) -> tuple[bool, bool]:
        cfg = self.config
        previous = self._previous_rotation_error
        self._previous_rotation_error = error
        if _norm(error) <= cfg.dead_band_rad:
            return True, False
        step = cfg.kp_rotation * error
        if previous is not None and cfg.kd_rotation > 0.0:
            step = step + cfg.kd_rotation * (error - previous)
        step, saturated = _clamp(step, cfg.max_step_rad)
        total = _log(_exp(step) @ self._rotation)
        total, bounded = _clamp(total, cfg.max_correction_rad)
        self._rotation = _exp(total)
        return False, saturated or bounded

    def _flange_offset(
        self, lever: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The correction about the target point as an offset of the flange: a rotation R
        about the flange moves the target by (R − I)·lever, which the translation undoes."""
        rotation = _log(self._rotation)
        if not rotation.any():
            return self._translation.copy(), rotation
        return self._translation - (self._rotation @ lever - lever), rotation
