"""Smoothing the measured error: a linear regression per zone, the zones chosen against σ.

Seed 002, 3.3.3: the measured sequence is cut into zones of equal numbers of points and a
straight line is fitted in each (least squares, error against time). The number of zones
comes from a constrained iteration: every zone keeps at least n = 40 points, and the
regression's RMS (eq. 3) is compared with the sensor's standard deviation σ:

- RMS ≫ σ: the lines miss the real path, the zones are too long;
- RMS = σ ± 0.01 mm: the gaps are the sensor's own, the smoothing represents the path;
- RMS ≪ σ: impossible, σ bounds what a regression can reach.

`choose_zones` tries 1, 2, 3 ... zones while each zone keeps n points and takes the first
count whose RMS is within σ + tolerance: the fewest zones that represent the path (the
seed's bias-variance compromise). If none does before the zones get too short, it keeps the
count with the lowest RMS and says the criterion was not met. Each coordinate is smoothed
on its own (seed 3.3.4), each with its own σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.correction.errors import CorrectionError

__all__ = [
    "MIN_POINTS_PER_ZONE",
    "RMS_TOLERANCE_M",
    "ZoneChoice",
    "ZoneFit",
    "choose_zones",
    "fit_zones",
    "interpolate_raw",
]

MIN_POINTS_PER_ZONE = 40
"""Seed 3.3.3: at least n = 40 measured points per regression."""

RMS_TOLERANCE_M = 0.01e-3
"""Seed 3.3.3: RMS = σ ± 0.01 mm is a representative smoothing."""


@dataclass(frozen=True)
class ZoneFit:
    """A piecewise linear fit y ≈ a_z + b_z·t over zones of consecutive samples.

    Zone z holds ``counts[z]`` samples and is valid from ``edges_s[z]`` to
    ``edges_s[z + 1]`` (the first and last zones extend without end). ``rms`` is eq. 3
    over every sample.
    """

    edges_s: NDArray[np.float64]
    intercept: NDArray[np.float64]
    slope: NDArray[np.float64]
    counts: NDArray[np.int64]
    rms: float

    @property
    def n_zones(self) -> int:
        return len(self.counts)

    def __call__(self, t_s: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t_s, dtype=float)
        z = np.clip(np.searchsorted(self.edges_s, t, side="right") - 1, 0, self.n_zones - 1)
        return self.intercept[z] + self.slope[z] * t


@dataclass(frozen=True)
class ZoneTrial:
    """One step of the iteration (seed fig. 8): zones, points in the smallest, RMS."""

    n_zones: int
    min_points: int
    rms: float


@dataclass(frozen=True)
class ZoneChoice:
    """The chosen fit, the rule's figures and every count tried."""

    fit: ZoneFit
    sigma: float
    tolerance: float
    min_points: int
    met: bool
    trials: tuple[ZoneTrial, ...]

    @property
    def n_zones(self) -> int:
        return self.fit.n_zones

    @property
    def rms(self) -> float:
        return self.fit.rms

    @property
    def points_per_zone(self) -> int:
        return int(self.fit.counts.min())


def fit_zones(t_s: ArrayLike, values: ArrayLike, n_zones: int) -> ZoneFit:
    """Least-squares lines over ``n_zones`` zones of (nearly) equal numbers of samples."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise CorrectionError(f"need n times and n values, got {t.shape} and {y.shape}")
    if not 1 <= n_zones <= len(t) // 2:
        raise CorrectionError(f"{len(t)} samples cannot make {n_zones} zones of ≥ 2 points")
    bounds = np.linspace(0, len(t), n_zones + 1).round().astype(int)
    intercept, slope = np.empty(n_zones), np.empty(n_zones)
    squares = 0.0
    for z in range(n_zones):
        tz, yz = t[bounds[z] : bounds[z + 1]], y[bounds[z] : bounds[z + 1]]
        centre = tz.mean()
        dt = tz - centre
        spread = float(dt @ dt)
        b = float(dt @ (yz - yz.mean())) / spread if spread > 0.0 else 0.0
        slope[z], intercept[z] = b, float(yz.mean()) - b * centre
        residual = yz - (intercept[z] + b * tz)
        squares += float(residual @ residual)
    edges = np.empty(n_zones + 1)
    edges[0], edges[-1] = -math.inf, math.inf
    inner = bounds[1:-1]
    edges[1:-1] = 0.5 * (t[inner - 1] + t[inner])
    return ZoneFit(edges, intercept, slope, np.diff(bounds), math.sqrt(squares / len(t)))


def choose_zones(
    t_s: ArrayLike,
    values: ArrayLike,
    sigma: float,
    min_points: int = MIN_POINTS_PER_ZONE,
    tolerance: float = RMS_TOLERANCE_M,
) -> ZoneChoice:
    """The seed's constrained iteration: the fewest zones with RMS ≤ σ + tolerance."""
    if not (math.isfinite(sigma) and sigma > 0.0):
        raise CorrectionError(f"the sensor's σ must be positive, got {sigma}")
    if min_points < 2:
        raise CorrectionError(f"a zone needs at least 2 points, got min_points={min_points}")
    t = np.asarray(t_s, dtype=float)
    if len(t) < min_points:
        raise CorrectionError(
            f"{len(t)} measured points cannot make one zone of {min_points} (seed 3.3.3)"
        )
    trials: list[ZoneTrial] = []
    fits: list[ZoneFit] = []
    for n_zones in range(1, len(t) // min_points + 1):
        fit = fit_zones(t, values, n_zones)
        trials.append(ZoneTrial(n_zones, int(fit.counts.min()), fit.rms))
        fits.append(fit)
        if fit.rms <= sigma + tolerance:
            return ZoneChoice(fit, sigma, tolerance, min_points, True, tuple(trials))
    best = min(fits, key=lambda f: f.rms)
    return ZoneChoice(best, sigma, tolerance, min_points, False, tuple(trials))


def interpolate_raw(t_s: ArrayLike, values: ArrayLike, at_s: ArrayLike) -> NDArray[np.float64]:
    """The raw measured error at other times, linearly between samples (no smoothing)."""
    return np.interp(np.asarray(at_s, dtype=float), np.asarray(t_s), np.asarray(values))
