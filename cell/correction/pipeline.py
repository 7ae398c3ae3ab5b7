"""Seed 002's correction process of a journaled run, end to end (3.3): a record in, a program out.

`analyse` synchronises the measurement with the program by the pause (and reports the
correlation's shift and residual beside it), and takes the error at every measured point
of the machining part against the path wanted. `correct` smooths it (zone regression, or
raw for the naive mirror) and mirrors the program that ran, keeping its points; given the
record of the run before (whose program this one was corrected from), it identifies the
error's response to the program from the two and takes the step with it instead.

σ is the sensor's: by default the scatter the pause itself shows (the seed's σ is the
C-track's sample-to-sample deviation, measured the same way, 2.2.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.correction.deviation import Deviation, deviation
from cell.correction.errors import CorrectionError
from cell.correction.metrics import ErrorStats, error_stats
from cell.correction.mirror import (
    Method,
    SmoothedError,
    identify_response,
    mirror,
    newton,
    path_frames,
    smooth,
)
from cell.correction.program import Program
from cell.correction.record import PathRecord
from cell.correction.smoothing import MIN_POINTS_PER_ZONE, RMS_TOLERANCE_M
from cell.correction.sync import SyncResult, by_correlation, by_pause

__all__ = ["Analysis", "Correction", "analyse", "correct"]

CORRELATION_SEARCH_S = 0.5


@dataclass(frozen=True)
class Analysis:
    """A run's synchronisation and error against the path wanted."""

    record: PathRecord
    program: Program
    target: Program
    sync: SyncResult
    correlation: SyncResult | None
    deviation: Deviation
    stats: ErrorStats

    @property
    def noise_m(self) -> float:
        return self.sync.noise_m if self.sync.noise_m is not None else math.nan


@dataclass(frozen=True)
class Correction:
    """The corrected program and how it was found."""

    analysis: Analysis
    error: SmoothedError
    program: Program
    sigma_m: float
    response: NDArray[np.float64] | None = None
    """M of the identified step (path frame), None for the seed's mirror."""

    @property
    def moved_m(self) -> NDArray[np.float64]:
        """How far each point moved, (n, 3) world."""
        return self.program.positions_m - self.analysis.program.positions_m


def analyse(record: PathRecord, orientation: bool = False) -> Analysis:
    """Sync by the pause, the correlation beside it, E at every measured point."""
    program, target = record.programs()
    measured = record.measured()
    sync = by_pause(measured.t_s, measured.positions_m, program)
    try:
        correlation = by_correlation(
            measured.t_s, measured.positions_m, program, sync.t0_s, CORRELATION_SEARCH_S
        )
    except CorrectionError:
        correlation = None
    dev = deviation(
        measured.t_s,
        measured.positions_m,
        program,
        sync.t0_s,
        target,
        rotations=measured.rotations if orientation else None,
    )
    return Analysis(record, program, target, sync, correlation, dev, error_stats(dev.position_m))


def correct(
    record: PathRecord,
    *,
    method: Method = "zones",
    sigma_m: float | None = None,
    sigma_rad: float | None = None,
    orientation: bool = False,
    min_points: int = MIN_POINTS_PER_ZONE,
    tolerance_m: float = RMS_TOLERANCE_M,
    gain: float = 1.0,
    previous: PathRecord | None = None,
) -> Correction:
    """The corrected program of ``record`` (seed 3.3.3-3.3.4), or with ``previous`` the step
    with the error's response identified from the two runs."""
    analysis = analyse(record, orientation)
    sigma = sigma_m if sigma_m is not None else analysis.noise_m
    if not (math.isfinite(sigma) and sigma > 0.0):
        raise CorrectionError(f"the sensor's σ is unknown ({sigma}); give it (--sigma)")
    sigma_r = sigma_rad if sigma_rad is not None else record.sigma_rotation_rad
    error = smooth(analysis.deviation, sigma, sigma_r, method, min_points, tolerance_m)
    if previous is None:
        return Correction(analysis, error, mirror(analysis.program, error, gain), sigma)
    before = analyse(previous)
    if not np.allclose(before.target.positions_m, analysis.target.positions_m, atol=1e-9):
        raise CorrectionError(
            f"run {previous.run_id} and run {record.run_id} were meant for different paths "
            "(their targets differ): the response is identified from two runs of one path"
        )
    first = smooth(before.deviation, sigma, None, method, min_points, tolerance_m)
    cut = analysis.program.cut_points
    frames = path_frames(analysis.target)
    offsets = (analysis.program.positions_m - before.program.positions_m)[cut]
    response = identify_response(
        offsets,
        first(before.program.point_times_s)[cut, :3],
        error(analysis.program.point_times_s)[cut, :3],
        frames[cut],
    )
    program = newton(analysis.program, analysis.target, error, response, frames)
    return Correction(analysis, error, program, sigma, response)
