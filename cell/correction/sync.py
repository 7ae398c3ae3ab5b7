"""Time synchronisation of the measured path with the program (seed 002, 3.3.1).

The measurement and the controller run on different clocks. The seed puts a 2 s pause in
the NC program: the tool stands still at the first point, and the measured path shows when
it starts to move. `by_pause` finds that instant to a fraction of a sample period: it
takes the rest position and noise from the pause, finds the first samples clearly away
from rest, and fits the program's own start of motion (its speed ramp along the first
segment) to them. `by_correlation` needs no pause: it slides the program's velocity along
the measured velocity and keeps the shift that correlates best. Velocity, not position: a
constant deviation of the robot (its static error, a lag along the path under the cutting
force) would otherwise be taken for a clock offset and hidden from the correction. Both
report their residual. Times in the measurement's clock, s; positions m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from cell.correction.errors import CorrectionError
from cell.correction.program import Program

__all__ = ["MIN_PAUSE_S", "SyncResult", "by_correlation", "by_pause"]

MIN_PAUSE_S = 0.5
"""The measurement must see the tool at rest at least this long before it moves."""

ONSET_SIGMAS = 6.0
"""A sample this many noise σ away from rest (and the next ones too) has left the pause."""

FIT_WINDOW_S = 0.4
"""The start of motion is fitted over this much of the first motion."""


@dataclass(frozen=True)
class SyncResult:
    """Where the program's time 0 (the start of motion) falls in the measurement's clock.

    ``residual_m`` is the RMS of what the sync's own fit leaves (the position along the
    first segment for the pause; for the correlation the position of the measured path
    against the shifted program, which also holds the robot's deviation).
    ``residual_mps`` is the correlation's velocity residual; ``correlation`` its peak.
    """

    method: str
    t0_s: float
    residual_m: float
    n_samples: int
    residual_mps: float | None = None
    correlation: float | None = None
    noise_m: float | None = None
    """The measurement's noise σ per coordinate seen during the pause (pause only)."""


def by_pause(
    t_s: NDArray[np.float64], positions_m: NDArray[np.float64], program: Program
) -> SyncResult:
    """The start of motion after the program's pause at its first point (seed 3.3.1)."""
    t, p = _check(t_s, positions_m)
    rest_n = int(np.searchsorted(t, t[0] + MIN_PAUSE_S))
    if rest_n < 5:
        raise CorrectionError(
            f"the measurement holds {rest_n} samples in its first {MIN_PAUSE_S:g} s; the "
            "pause needs more to be seen"
        )
    noise = _noise(p)
    rest = np.median(p[:rest_n], axis=0)
    distance = np.linalg.norm(p - rest, axis=1)
    threshold = ONSET_SIGMAS * max(noise, 1e-7) * math.sqrt(3.0)
    away = distance > threshold
    persistent = away & np.roll(away, -1) & np.roll(away, -2)
    persistent[-2:] = False
    if not persistent.any():
        raise CorrectionError(
            f"the tool never leaves its rest position by more than {threshold * 1e3:.3f} mm "
            "in the measurement: it holds no motion to synchronise with"
        )
    onset = int(np.argmax(persistent))
    if onset >= rest_n + 3:  # the noise of the pause itself, clear of the start of motion
        noise = _noise(p[: onset - 2])
    if onset < rest_n:
        raise CorrectionError(
            f"the tool moves {t[onset] - t[0]:.2f} s after the measurement starts; it must "
            f"see the program's pause at rest for at least {MIN_PAUSE_S:g} s"
        )
    first = program.positions_m[1] - program.positions_m[0]
    direction = first / np.linalg.norm(first)
    along = (p - rest) @ direction
    coarse = _coarse_onset(t, along, onset, threshold, program)
    first_length = float(program.arc_m[1])
    span = min(FIT_WINDOW_S, float(program.time_at_arc(first_length)))
    window = (t >= coarse - 0.2) & (t <= coarse + span)
    tw, aw = t[window], along[window]

    def cost(t0: float) -> float:
        model = np.minimum(program.arc_at(tw - t0), first_length)
        return float(np.sum((aw - model) ** 2))

    period = float(np.median(np.diff(t)))
    found = minimize_scalar(
        cost, bounds=(coarse - 3 * period, coarse + 3 * period), method="bounded"
    )
    t0 = float(found.x)
    residual = math.sqrt(cost(t0) / max(len(tw), 1))
    return SyncResult("pause", t0, residual, int(window.sum()), noise_m=noise)


def _noise(p: NDArray[np.float64]) -> float:
    """σ per coordinate from second differences (a smooth path's are ~0), robustly."""
    second = p[2:] - 2.0 * p[1:-1] + p[:-2]
    mad = np.median(np.abs(second - np.median(second, axis=0)), axis=0)
    return float(np.mean(1.4826 * mad / math.sqrt(6.0)))


def _coarse_onset(
    t: NDArray[np.float64],
    along: NDArray[np.float64],
    onset: int,
    threshold: float,
    program: Program,
) -> float:
    """The start of motion from the first sample away from rest and the program's ramp."""
    s = max(float(along[onset]), threshold)
    return float(t[onset] - program.time_at_arc(s))


def by_correlation(
    t_s: NDArray[np.float64],
    positions_m: NDArray[np.float64],
    program: Program,
    around_s: float | None = None,
    search_s: float | None = None,
) -> SyncResult:
    """The shift that best aligns the program's velocity with the measured velocity.

    Searches ``around_s`` ± ``search_s`` (default: every shift that keeps half the program
    inside the measurement), on a grid of a quarter sample period, then refines the peak.
    """
    t, p = _check(t_s, positions_m)
    if len(t) < 10:
        raise CorrectionError(f"{len(t)} samples are too few to correlate a path")
    velocity = _velocity(t, p)
    duration = program.duration_s
    if around_s is None:
        lo, hi = t[0] - 0.5 * duration, t[-1] - 0.5 * duration
    else:
        half = search_s if search_s is not None else 1.0
        lo, hi = around_s - half, around_s + half
    period = float(np.median(np.diff(t)))
    grid = np.arange(lo, hi + 0.25 * period, 0.25 * period)
    scores = np.array([_correlation(t, velocity, program, t0) for t0 in grid])
    if not np.isfinite(scores).any():
        raise CorrectionError("the measured path and the program never overlap in time")
    best = float(grid[int(np.nanargmax(scores))])
    found = minimize_scalar(
        lambda t0: -_correlation(t, velocity, program, t0),
        bounds=(best - 0.5 * period, best + 0.5 * period),
        method="bounded",
    )
    t0 = float(found.x)
    inside = (t - t0 >= 0.0) & (t - t0 <= duration)
    v_prog = program.velocities_at(t[inside] - t0)
    residual_v = float(np.sqrt(np.mean(np.sum((velocity[inside] - v_prog) ** 2, axis=1))))
    residual_p = float(
        np.sqrt(np.mean(np.sum((p[inside] - program.positions_at(t[inside] - t0)) ** 2, axis=1)))
    )
    return SyncResult(
        "correlation",
        t0,
        residual_p,
        int(inside.sum()),
        residual_mps=residual_v,
        correlation=-float(found.fun),
    )


def _correlation(
    t: NDArray[np.float64], velocity: NDArray[np.float64], program: Program, t0: float
) -> float:
    """Normalised correlation of the velocities where the program moves; NaN if too short."""
    tau = t - t0
    inside = (tau >= 0.0) & (tau <= program.duration_s)
    if inside.sum() < 0.5 * program.duration_s / max(float(np.median(np.diff(t))), 1e-9):
        return math.nan
    v_prog = program.velocities_at(tau[inside])
    v_meas = velocity[inside]
    norm = math.sqrt(float(np.sum(v_meas * v_meas)) * float(np.sum(v_prog * v_prog)))
    return float(np.sum(v_meas * v_prog)) / norm if norm > 0.0 else math.nan


def _velocity(t: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Central differences on the (possibly uneven) sample times."""
    return np.gradient(p, t, axis=0)


def _check(
    t_s: NDArray[np.float64], positions_m: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(positions_m, dtype=float)
    if t.ndim != 1 or p.shape != (len(t), 3):
        raise CorrectionError(f"need n times and (n, 3) positions, got {t.shape}, {p.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise CorrectionError("the measurement holds a time or position that is not finite")
    if len(t) > 1 and np.any(np.diff(t) <= 0.0):
        raise CorrectionError("the measurement's times must increase")
    return t, p
