"""The simulated Renishaw QC20-W ballbar: the true distance between its two balls.

Bath sec. 6: a telescoping transducer between a ball on a pivot (on a tripod) and a ball in
a cup at the tool; it reads the deviation of their distance from its calibrated length,
with a resolution of 0.1 µm and an uncertainty of 0.7 µm + 0.3 % of the deviation, "at
least an order of magnitude better" than the tracker, which is why the seed validates the
loop with it. Here it reads the simulation's truth, as an independent instrument should:
the controller never sees it. Per instrument (seed), the uncertainty is drawn once as an
offset (0.7 µm taken as 2σ) and a gain error on the deviation (0.3 % as 2σ); readings are
quantised to the resolution.

The 600 mm length artefact the seed built for the test (±7.3 µm, k = 1, sec. 6.1) is not
modelled: the ballbar's length is its true one, so its own calibration adds nothing to the
figures it reads.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from devices.sim.seeding import rng_for

__all__ = ["QC20W_OFFSET_2SIGMA_M", "QC20W_RESOLUTION_M", "SimBallbar"]

QC20W_RESOLUTION_M = 0.1e-6
QC20W_OFFSET_2SIGMA_M = 0.7e-6
QC20W_GAIN_2SIGMA = 0.003


class SimBallbar:
    """A ballbar of length ``length_m`` pivoting about ``pivot_m`` (world), from truth."""

    def __init__(self, pivot_m: ArrayLike, length_m: float, seed: int = 0) -> None:
        pivot = np.asarray(pivot_m, dtype=float)
        if pivot.shape != (3,) or not np.all(np.isfinite(pivot)):
            raise ValueError(f"the ballbar's pivot must be a finite 3-vector, got {pivot_m!r}")
        if not (math.isfinite(length_m) and length_m > 0.0):
            raise ValueError(f"the ballbar's length must be positive, got {length_m}")
        self.pivot_m = pivot
        self.length_m = float(length_m)
        rng = rng_for(seed, "ballbar", "calibration")
        self._offset = 0.5 * QC20W_OFFSET_2SIGMA_M * float(rng.standard_normal())
        self._gain = 1.0 + 0.5 * QC20W_GAIN_2SIGMA * float(rng.standard_normal())

    def true_deviation(self, ball_m: NDArray[np.float64]) -> float:
        """The true distance between the balls minus the length, m."""
        return float(np.linalg.norm(np.asarray(ball_m) - self.pivot_m)) - self.length_m

    def read(self, ball_m: NDArray[np.float64]) -> float:
        """What the transducer reports for the tool ball at ``ball_m`` (world), m."""
        deviation = self._gain * self.true_deviation(ball_m) + self._offset
        return round(deviation / QC20W_RESOLUTION_M) * QC20W_RESOLUTION_M
