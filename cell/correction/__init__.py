"""Off-line mirror correction of a recorded tool path (seed 002, Carriere et al., 3.3).

A path is run once while an external sensor measures the tool; the measured path is
synchronised with the program (`sync`), the error taken at every measured point
(`deviation`), smoothed by a linear regression per zone chosen against the sensor's σ
(`smoothing`), and the program rewritten with the same points, each moved against the
smoothed error at its time (`mirror`). A second run corrects again, plainly or with the
error's response to the program identified from the two runs. Pure: arrays in, programs
out; no clocks, no I/O. docs/mirror-correction.md tells the method and its figures.
"""

from cell.correction.deviation import Deviation, deviation
from cell.correction.errors import CorrectionError
from cell.correction.metrics import ErrorStats, error_stats, share_removed
from cell.correction.mirror import (
    SmoothedError,
    identify_response,
    mirror,
    newton,
    path_frames,
    smooth,
)
from cell.correction.program import Program
from cell.correction.smoothing import (
    MIN_POINTS_PER_ZONE,
    RMS_TOLERANCE_M,
    ZoneChoice,
    ZoneFit,
    choose_zones,
    fit_zones,
)
from cell.correction.sync import SyncResult, by_correlation, by_pause

__all__ = [
    "MIN_POINTS_PER_ZONE",
    "RMS_TOLERANCE_M",
    "CorrectionError",
    "Deviation",
    "ErrorStats",
    "Program",
    "SmoothedError",
    "SyncResult",
    "ZoneChoice",
    "ZoneFit",
    "by_correlation",
    "by_pause",
    "choose_zones",
    "deviation",
    "error_stats",
    "fit_zones",
    "identify_response",
    "mirror",
    "newton",
    "path_frames",
    "share_removed",
    "smooth",
]
