"""The iterative compensation law S = B·L⁻¹·R and a loop an executor steps (thesis ch. 4).

For the controlled point P (a capto, the drill bushing), all three in world:

- B, the reference pose of P, from CAD;
- L, the pose of P measured by the tracker;
- R, the pose of P as the robot reports it.

The gain-1 law is V = B·L⁻¹ and S = V·R (thesis eqs. 4.11-4.12). For a gain K the
correction is decomposed about P, not about the world origin: Δp = S.pos − R.pos and
ΔR = S.rot·R.rotᵀ (which equals V.rot), and the step is K·Δp and ΔR^K (the rotation
vector times K). That keeps the step the same whichever frame world is, matches
thesis eq. 4.3 for translation, and saturates naturally: the position part is a
length at P and the rotation part is an angle, each clamped on its own. (The SE(3)
power V^K is frame-covariant too, but its translation is a screw about the world
origin, which a saturation in millimetres cannot bound sensibly.)

Everything is pure: no clocks, no I/O. `CompensationLoop` is driven one measurement
at a time by whoever owns the devices, and it reports when to stop. The hot path
works on 4×4 numpy matrices and builds `Pose` objects only for its results.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from cell.geometry import Pose, PoseError, pose_error
from cell.se3 import invert_transform, matrix_from_rotvec, norm3, rotvec_from_matrix
from cell.uncertainty import PointUncertainty

__all__ = [
    "CompensationLoop",
    "Correction",
    "DecisionRule",
    "DivergenceDetector",
    "Iteration",
    "LoopConfig",
    "LoopStatus",
    "OscillationDetector",
    "Step",
    "accepts",
    "apply_correction",
    "check_gain",
    "compensation_step",
    "correction_about_point",
    "error_pose",
    "saturate_correction",
    "scale_correction",
    "steer_pose",
]

DEFAULT_MAX_STEP_POSITION_M = 2e-3
"""Per-step translation limit: the thesis bounds the robot's deviation n at ≈ ±2 mm (4.5.1)."""

DEFAULT_MAX_STEP_ROTATION_RAD = 0.01
"""Per-step rotation limit.

0.01 rad moves a point 0.2 m from the flange (typical bushing and capto levers) by 2 mm,
the same as the position limit; it is 20 × a_r, and about five times the IRB4400's
orientation error (≈ 1 mm over 0.5 m), so it binds only on a corrupt measurement.
"""


# -- the law as pure functions ---------------------------------------------------------------
def error_pose(reference: Pose, measured: Pose) -> Pose:
    """V = B·L⁻¹ (thesis eq. 4.11): the motion that would carry L onto B, in world.

    Its rotation is the orientation error; its translation depends on where world has
    its origin, so use `cell.geometry.pose_error` for the error metrics.
    """
    return Pose.from_matrix_unchecked(reference.matrix @ invert_transform(measured.matrix))


def steer_pose(reference: Pose, measured: Pose, reported: Pose) -> Pose:
    """S = V·R = B·L⁻¹·R (thesis eq. 4.12): the pose of P to command with gain 1."""
    return Pose.from_matrix_unchecked(
        reference.matrix @ invert_transform(measured.matrix) @ reported.matrix
    )


@dataclass(frozen=True)
class Correction:
    """A step of the controlled point P, decomposed about P, in world axes.

    ``translation_m`` is Δp = S.pos − R.pos in metres (thesis eq. 4.2);
    ``rotation_rad`` is the rotation vector of ΔR = S.rot·R.rotᵀ (= V.rot, eq. 4.10).
    """

    translation_m: NDArray[np.float64]
    rotation_rad: NDArray[np.float64]

    @property
    def position_norm_m(self) -> float:
        return norm3(self.translation_m)

    @property
    def angle_rad(self) -> float:
        return norm3(self.rotation_rad)


def correction_about_point(reported: Pose, steer: Pose) -> Correction:
    """The step from R to S about P: Δp = S.pos − R.pos, ΔR = S.rot·R.rotᵀ (eqs. 4.2, 4.10)."""
    r, s = reported.matrix, steer.matrix
    return Correction(s[:3, 3] - r[:3, 3], rotvec_from_matrix(s[:3, :3] @ r[:3, :3].T))


def scale_correction(correction: Correction, gain: float) -> Correction:
    """K·Δp and ΔR^K (rotation vector × K), for any real K.

    This is the controller block K of thesis fig. 4.3 and accepts gains the loop
    refuses, so that the instability outside 0 < K < 2 (eq. 4.14) can be shown.
    """
    return Correction(gain * correction.translation_m, gain * correction.rotation_rad)


def saturate_correction(
    correction: Correction, max_position_m: float, max_rotation_rad: float
) -> tuple[Correction, bool, bool]:
    """Clamp ‖Δp‖ and the angle of ΔR, each keeping its direction.

    Returns the clamped correction and whether the position and the rotation part were
    clamped. Both limits are lengths/angles at P, so saturation is frame-invariant.
    """
    if not max_position_m > 0.0 or not max_rotation_rad > 0.0:
        raise ValueError(
            f"saturation limits must be positive, got {max_position_m} m and {max_rotation_rad} rad"
        )
    translation, rotation = correction.translation_m, correction.rotation_rad
    norm, angle = correction.position_norm_m, correction.angle_rad
    position_saturated, rotation_saturated = norm > max_position_m, angle > max_rotation_rad
    if position_saturated:
        translation = translation * (max_position_m / norm)
    if rotation_saturated:
        rotation = rotation * (max_rotation_rad / angle)
    return Correction(translation, rotation), position_saturated, rotation_saturated


def apply_correction(reported: Pose, correction: Correction) -> Pose:
    """S_K: S_K.pos = R.pos + Δp and S_K.rot = ΔR·R.rot, the step taken about P."""
    r = reported.matrix
    m = np.eye(4)
    m[:3, :3] = matrix_from_rotvec(np.asarray(correction.rotation_rad, dtype=float)) @ r[:3, :3]
    m[:3, 3] = r[:3, 3] + correction.translation_m
    return Pose.from_matrix_unchecked(m)


def check_gain(gain: float) -> float:
    """Return ``gain`` if 0 < K < 2, the stability region of thesis eq. 4.14, else raise."""
    if not (isinstance(gain, int | float) and math.isfinite(gain) and 0.0 < gain < 2.0):
        raise ValueError(
            f"gain K = {gain!r} is outside 0 < K < 2: the loop's pole at z = 1 − K would lie "
            "on or outside the unit circle and the compensation would not converge "
            "(thesis eq. 4.14); use K = 1, the thesis's choice"
        )
    return float(gain)


@dataclass(frozen=True)
class Step:
    """One application of the law: V, the gain-1 S, and the pose to command."""

    error: Pose
    """V = B·L⁻¹ (eq. 4.11)."""
    steer_unit_gain: Pose
    """S = B·L⁻¹·R (eq. 4.12)."""
    correction: Correction
    """K·(Δp, ΔR) after saturation, about P."""
    steer: Pose
    """S_K = the saturated, gain-scaled step applied to R: the pose of P to command."""
    position_saturated: bool
    rotation_saturated: bool


def compensation_step(
    reference: Pose,
    measured: Pose,
    reported: Pose,
    gain: float = 1.0,
    max_position_m: float = DEFAULT_MAX_STEP_POSITION_M,
    max_rotation_rad: float = DEFAULT_MAX_STEP_ROTATION_RAD,
) -> Step:
    """V = B·L⁻¹, S = V·R (eqs. 4.11-4.12), scaled by 0 < K < 2 and saturated about P.

    With K = 1 and no saturation, ``steer`` equals S to rounding.
    """
    check_gain(gain)
    b, l_m, r = reference.matrix, measured.matrix, reported.matrix
    v = b @ invert_transform(l_m)
    s = v @ r
    # ΔR = S.rot·R.rotᵀ = V.rot
    unit = Correction(s[:3, 3] - r[:3, 3], rotvec_from_matrix(v[:3, :3]))
    scaled = scale_correction(unit, gain)
    clamped, position_saturated, rotation_saturated = saturate_correction(
        scaled, max_position_m, max_rotation_rad
    )
    # S_K is rebuilt from exp(ΔR)·R.rot rather than taken as the product V·R: fed back
    # through a loop, products of transposes lose orthonormality exponentially.
    steer = apply_correction(reported, clamped)
    return Step(
        error=Pose.from_matrix_unchecked(v),
        steer_unit_gain=Pose.from_matrix_unchecked(s),
        correction=clamped,
        steer=steer,
        position_saturated=position_saturated,
        rotation_saturated=rotation_saturated,
    )


# -- the loop an executor drives -------------------------------------------------------------
class LoopStatus(StrEnum):
    RUNNING = "running"
    CONVERGED = "converged"
    DIVERGED = "diverged"
    ITERATION_LIMIT = "iteration_limit"
    TIMEOUT = "timeout"


DecisionRule = Literal["simple", "guarded"]
"""How a measured error is accepted (ISO 14253-1): ``simple`` ε ≤ a, the thesis's rule
(4.6); ``guarded`` ε + U ≤ a, so that the true error is within a at the coverage of U."""


class LoopConfig(BaseModel):
    """Gain, tolerances, limits and stopping rules of one compensated move."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    gain: float = Field(1.0, description="K, 0 < K < 2 (thesis 4.5.1); 1 is the thesis's choice")
    position_tolerance_m: float = Field(5e-5, gt=0.0, description="a_p (thesis 4.6)")
    rotation_tolerance_rad: float = Field(5e-4, gt=0.0, description="a_r (thesis 4.6)")
    max_step_position_m: float = Field(
        DEFAULT_MAX_STEP_POSITION_M, gt=0.0, description="saturation of ‖Δp‖ per step"
    )
    max_step_rotation_rad: float = Field(
        DEFAULT_MAX_STEP_ROTATION_RAD, gt=0.0, description="saturation of the angle per step"
    )
    max_iterations: int = Field(20, ge=1, description="steer commands allowed before giving up")
    timeout_s: float = Field(10.0, gt=0.0, description="thesis 8.2: ±50 µm within 10 s")
    divergence_steps: int = Field(
        3, ge=2, description="consecutive growing errors that declare divergence"
    )
    divergence_margin: float = Field(
        0.5,
        ge=0.0,
        description="growth per step, in tolerances, that counts as growing; an oscillation "
        "that loses less than this per period does not shrink",
    )
    divergence_excess: float = Field(
        3.0, ge=0.0, description="how far, in tolerances, above its best the error must be"
    )
    decision_rule: DecisionRule = Field(
        "simple", description="simple: ε ≤ a (thesis 4.6); guarded: ε + U(P) ≤ a (ISO 14253-1)"
    )

    @field_validator("gain")
    @classmethod
    def _stable_gain(cls, value: float) -> float:
        return check_gain(value)


@dataclass(frozen=True)
class Iteration:
    """What one measurement did to the loop: errors, the steer pose and the new status."""

    index: int
    elapsed_s: float
    error: Pose
    """V = B·L⁻¹ (eq. 4.11)."""
    steer: Pose | None
    """The pose of P to command next; None once the loop has ended (command nothing)."""
    position_error_m: float
    """ε_p = ‖B.pos − L.pos‖ (eq. 4.15, about P)."""
    rotation_error_rad: float
    """ε_r, the angle of B.rot·L.rotᵀ (eq. 4.16)."""
    step_position_m: float
    step_rotation_rad: float
    position_saturated: bool
    rotation_saturated: bool
    status: LoopStatus
    reason: str
    uncertainty: PointUncertainty | None = None
    """U(P) of the measurement L, when the executor gave it."""


class DivergenceDetector:
    """Declares an error sequence divergent, robustly against measurement noise.

    Divergent: the error grew by more than ``margin`` tolerances in each of the last
    ``steps`` updates *and* now lies more than ``excess`` tolerances above the smallest
    value it has had. A loop that truly diverges grows by a factor |1 − K| > 1 per step
    (or by the saturation limit each step) and meets both conditions within a few
    steps. Measurement noise at the tolerance (the unaveraged LTD800 at 4 m, σ = 20 µm
    per coordinate, against a_p = 50 µm) makes ε wander between about 0.2 and 3
    tolerances: three rises in a row happen there, but not three that also end three
    tolerances above the best.
    """

    def __init__(
        self, tolerance: float, steps: int = 3, margin: float = 0.5, excess: float = 3.0
    ) -> None:
        if not tolerance > 0.0 or steps < 1 or margin < 0.0 or excess < 0.0:
            raise ValueError(
                f"divergence rule needs tolerance > 0, steps ≥ 1, margin and excess ≥ 0; "
                f"got {tolerance}, {steps}, {margin}, {excess}"
            )
        self.tolerance, self.steps, self.margin, self.excess = tolerance, steps, margin, excess
        self._last = math.nan
        self._best = math.inf
        self._rising = 0

    def update(self, error: float) -> bool:
        """Add the next error; True once the sequence counts as divergent."""
        grew = error - self._last > self.margin * self.tolerance  # False for the first (nan)
        self._rising = self._rising + 1 if grew else 0
        self._last = error
        self._best = min(self._best, error)
        return self._rising >= self.steps and error - self._best > self.excess * self.tolerance


class OscillationDetector:
    """Declares an error oscillating without decay: diverged, though it never grows.

    A robot that moves more than twice what it is told overshoots each correction; under
    the per-step saturation the error then swings from side to side at a constant
    amplitude (a 3× overshoot from 3.8 mm: +3.8, −2.2, +3.8, ... mm), which
    `DivergenceDetector` never sees grow. Oscillating: each of the last ``steps`` errors
    points against the one before it (a negative dot product), none is smaller than the
    error one period (two steps) before it by more than ``margin`` tolerances (the
    amplitude does not shrink), and all lie more than ``excess`` tolerances from zero. A
    loop that converges while it overshoots (an effective gain below 2) shrinks every
    period; noise at the tolerance reverses half the time but stays below ``excess``
    tolerances.
    """

    def __init__(
        self, tolerance: float, steps: int = 3, margin: float = 0.5, excess: float = 3.0
    ) -> None:
        if not tolerance > 0.0 or steps < 2 or margin < 0.0 or excess < 0.0:
            raise ValueError(
                f"oscillation rule needs tolerance > 0, steps ≥ 2, margin and excess ≥ 0; "
                f"got {tolerance}, {steps}, {margin}, {excess}"
            )
        self.tolerance, self.steps, self.margin, self.excess = tolerance, steps, margin, excess
        self._history: list[NDArray[np.float64]] = []

    def update(self, error: NDArray[np.float64]) -> bool:
        """Add the next error vector (about P, world axes); True once it oscillates."""
        self._history = [*self._history[-self.steps :], np.asarray(error, dtype=float)]
        recent = self._history
        if len(recent) <= self.steps:
            return False
        norms = [norm3(e) for e in recent]
        if min(norms) <= self.excess * self.tolerance:
            return False
        reversals = all(float(a @ b) < 0.0 for a, b in itertools.pairwise(recent))
        slack = self.margin * self.tolerance
        sustained = all(
            later >= earlier - slack for earlier, later in zip(norms, norms[2:], strict=False)
        )
        return reversals and sustained


def accepts(config: LoopConfig, error: PoseError, uncertainty: PointUncertainty | None) -> bool:
    """The task's decision rule on one measured error: ε ≤ a (thesis 4.6), or with the
    guarded rule ε + U(P) ≤ a (ISO 14253-1; without U it cannot accept)."""
    u_p = u_r = 0.0
    if config.decision_rule == "guarded":
        if uncertainty is None:
            return False
        u_p, u_r = uncertainty.position_m, uncertainty.rotation_rad or 0.0
    return (
        error.position_m + u_p <= config.position_tolerance_m
        and error.rotation_rad + u_r <= config.rotation_tolerance_rad
    )


class CompensationLoop:
    """Steps S = B·L⁻¹·R towards one reference until it converges or a limit is hit.

    The executor measures L (a window mean, thesis 3.2.5), reads R, and calls
    `update`; while the status is RUNNING it commands ``steer``, waits for the robot
    to settle and measures again. Elapsed time comes from the executor, so the loop
    holds no clock and is replayable. ``max_iterations`` counts steer commands: the
    measurement after the last allowed one decides converged or iteration_limit.

    The loop diverges when ε_p or ε_r grows (`DivergenceDetector`) or its error swings
    from side to side without decaying (`OscillationDetector`). The decision rule accepts
    ε ≤ a (simple, thesis 4.6) or ε + U(P) ≤ a (guarded, ISO 14253-1).
    """

    def __init__(self, reference: Pose, config: LoopConfig | None = None) -> None:
        if not isinstance(reference, Pose):
            raise ValueError(f"reference must be a cell.geometry.Pose, got {reference!r}")
        self.reference = reference
        self.config = config if config is not None else LoopConfig()
        self._history: list[Iteration] = []
        cfg = self.config
        rule = (cfg.divergence_steps, cfg.divergence_margin, cfg.divergence_excess)
        self._divergence_p = DivergenceDetector(cfg.position_tolerance_m, *rule)
        self._divergence_r = DivergenceDetector(cfg.rotation_tolerance_rad, *rule)
        swing = (cfg.divergence_steps, cfg.divergence_margin, cfg.divergence_excess)
        self._oscillation_p = OscillationDetector(cfg.position_tolerance_m, *swing)
        self._oscillation_r = OscillationDetector(cfg.rotation_tolerance_rad, *swing)
        self.status = LoopStatus.RUNNING

    @property
    def iterations(self) -> tuple[Iteration, ...]:
        return tuple(self._history)

    def update(
        self,
        measured: Pose,
        reported: Pose,
        elapsed_s: float,
        uncertainty: PointUncertainty | None = None,
    ) -> Iteration:
        """Take one measurement of P (L) and the robot's report (R) and decide the next step.

        ``uncertainty`` is U(P) of L; the guarded decision rule needs it.
        """
        if self.status is not LoopStatus.RUNNING:
            raise RuntimeError(
                f"the compensation loop has already ended ({self.status.value}); start a new one"
            )
        previous = self._history[-1] if self._history else None
        if not math.isfinite(elapsed_s) or elapsed_s < 0.0:
            raise ValueError(f"elapsed_s must be finite and ≥ 0, got {elapsed_s}")
        if previous is not None and elapsed_s < previous.elapsed_s:
            raise ValueError(
                f"elapsed_s went backwards: {elapsed_s} s after {previous.elapsed_s} s"
            )
        cfg = self.config
        if cfg.decision_rule == "guarded" and uncertainty is None:
            raise ValueError("the guarded decision rule (ε + U ≤ a) needs U(P) of each measurement")
        error = pose_error(self.reference, measured)
        status, reason = self._decide(
            error, _error_vectors(self.reference, measured), elapsed_s, uncertainty
        )
        step = compensation_step(
            self.reference,
            measured,
            reported,
            cfg.gain,
            cfg.max_step_position_m,
            cfg.max_step_rotation_rad,
        )
        running = status is LoopStatus.RUNNING
        iteration = Iteration(
            index=len(self._history),
            elapsed_s=float(elapsed_s),
            error=step.error,
            steer=step.steer if running else None,
            position_error_m=error.position_m,
            rotation_error_rad=error.rotation_rad,
            step_position_m=step.correction.position_norm_m if running else 0.0,
            step_rotation_rad=step.correction.angle_rad if running else 0.0,
            position_saturated=step.position_saturated and running,
            rotation_saturated=step.rotation_saturated and running,
            status=status,
            reason=reason,
            uncertainty=uncertainty,
        )
        self._history.append(iteration)
        self.status = status
        return iteration

    def _decide(
        self,
        error: PoseError,
        vectors: tuple[NDArray[np.float64], NDArray[np.float64]],
        elapsed_s: float,
        uncertainty: PointUncertainty | None,
    ) -> tuple[LoopStatus, str]:
        cfg = self.config
        a_p, a_r = cfg.position_tolerance_m, cfg.rotation_tolerance_rad
        summary = (
            f"ε_p = {error.position_m * 1e6:.1f} µm (a_p {a_p * 1e6:.1f} µm), "
            f"ε_r = {error.rotation_rad:.2e} rad (a_r {a_r:.2e} rad)"
        )
        if uncertainty is not None:
            summary += f", {uncertainty.summary()}"
        if accepts(cfg, error, uncertainty):
            rule = "ε + U ≤ a (guarded)" if cfg.decision_rule == "guarded" else "ε ≤ a"
            return LoopStatus.CONVERGED, f"within tolerance, {rule}: {summary}"
        diverged_p = self._divergence_p.update(error.position_m)
        diverged_r = self._divergence_r.update(error.rotation_rad)
        swinging_p = self._oscillation_p.update(vectors[0])
        swinging_r = self._oscillation_r.update(vectors[1])
        if diverged_p or diverged_r:
            which = "position" if diverged_p else "rotation"
            return LoopStatus.DIVERGED, (
                f"the {which} error grew in each of the last {cfg.divergence_steps} steps "
                f"to {cfg.divergence_excess:g} tolerances above its best: {summary}; check the "
                "calibration (T_world_base, T_flange_P) and that the tracker sees the right "
                "reflector"
            )
        if swinging_p or swinging_r:
            which = "position" if swinging_p else "rotation"
            return LoopStatus.DIVERGED, (
                f"the {which} error swung from side to side in each of the last "
                f"{cfg.divergence_steps} steps without decaying: the robot moves more than "
                f"twice the correction it is sent: {summary}; lower the gain (gain < 1) or "
                "check the robot's motion and the chain T_flange_P"
            )
        if elapsed_s >= cfg.timeout_s:
            return LoopStatus.TIMEOUT, f"no convergence within {cfg.timeout_s} s: {summary}"
        if len(self._history) >= cfg.max_iterations:
            return LoopStatus.ITERATION_LIMIT, (
                f"no convergence after {cfg.max_iterations} steps: {summary}"
            )
        return LoopStatus.RUNNING, summary


def _error_vectors(
    reference: Pose, measured: Pose
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """B.pos − L.pos and the rotation vector of B.rot·L.rotᵀ: the errors about P, world axes."""
    b, m = reference.matrix, measured.matrix
    return b[:3, 3] - m[:3, 3], rotvec_from_matrix(b[:3, :3] @ m[:3, :3].T)
