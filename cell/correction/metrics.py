"""The seed's performance indicators of a path (seed 002, table 2) and the share removed.

Table 2 gives, per axis, the mean error and the RMS of the error signal, and the "vector":
the norm of the mean error vector (2.484 mm before correction, 0.329 mm after; the 87 %
of the abstract is 1 − 0.329 / 2.484 ≈ 0.87). The RMS vector, the norm of the per-axis
RMS, also counts what varies along the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ErrorStats", "error_stats", "share_removed"]


@dataclass(frozen=True)
class ErrorStats:
    """Mean and RMS of a position error signal, per axis and as vectors (m)."""

    mean_m: NDArray[np.float64]
    rms_m: NDArray[np.float64]
    n: int

    @property
    def mean_norm_m(self) -> float:
        """Table 2's "vector": the norm of the mean error vector."""
        return float(np.linalg.norm(self.mean_m))

    @property
    def rms_norm_m(self) -> float:
        return float(np.linalg.norm(self.rms_m))


def error_stats(errors_m: ArrayLike) -> ErrorStats:
    """Table 2's indicators of (n, 3) position errors."""
    e = np.asarray(errors_m, dtype=float)
    if e.ndim != 2 or e.shape[1] != 3 or len(e) == 0:
        raise ValueError(f"need (n ≥ 1, 3) position errors, got {e.shape}")
    return ErrorStats(e.mean(axis=0), np.sqrt(np.mean(e * e, axis=0)), len(e))


def share_removed(before: ErrorStats, after: ErrorStats) -> tuple[float, float]:
    """(by the mean vector, by the RMS vector): 1 − after / before, as fractions."""

    def share(b: float, a: float) -> float:
        return 1.0 - a / b if b > 0.0 else math.nan

    return share(before.mean_norm_m, after.mean_norm_m), share(before.rms_norm_m, after.rms_norm_m)
