"""The cell's calibrations, one module per method (thesis ch. 6; Bath sec. 3-5).

Pure mathematics on numpy and scipy: no I/O, no clocks. Every fit returns the
transforms it finds with its residual statistics, and raises `CalibrationError` (a
`ValueError`) naming the problem when the data cannot determine them.
"""

from __future__ import annotations

from cell.calibration.adapter import AdapterFit, fit_reflector_adapter
from cell.calibration.bushing import BushingFit, fit_bushing
from cell.calibration.circle import Circle, fit_circle
from cell.calibration.co_optimisation import (
    CoOptimisation,
    PositionCoOptimisation,
    closed_form,
    co_optimise,
    co_optimise_positions,
)
from cell.calibration.direct import direct_world_base
from cell.calibration.drill_frame import DrillFrameFit, fit_drill_frame
from cell.calibration.fit import BALL_PRISM_RADIUS_M, CalibrationError, FitStatistics
from cell.calibration.relations import c2_capto, capto_frame, reflector_bushing, relative
from cell.calibration.rigid_fit import RigidFit, fit_rigid
from cell.calibration.smr_offset import SmrOffset, smr_offset_from_wrist_circles

__all__ = [
    "BALL_PRISM_RADIUS_M",
    "AdapterFit",
    "BushingFit",
    "CalibrationError",
    "Circle",
    "CoOptimisation",
    "DrillFrameFit",
    "FitStatistics",
    "PositionCoOptimisation",
    "RigidFit",
    "SmrOffset",
    "c2_capto",
    "capto_frame",
    "closed_form",
    "co_optimise",
    "co_optimise_positions",
    "direct_world_base",
    "fit_bushing",
    "fit_circle",
    "fit_drill_frame",
    "fit_reflector_adapter",
    "fit_rigid",
    "reflector_bushing",
    "relative",
    "smr_offset_from_wrist_circles",
]
