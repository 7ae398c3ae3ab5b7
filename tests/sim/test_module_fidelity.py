"""Thesis 8.2 on the simulated cell: a hexapod reconfigured to ±50 µm / ±0.0005 rad in 10 s.

The procedure is `cell.bench.fidelity.module.hexapod_positioning` (figs. 8.1 and 8.6,
with the chuck calibration of 6.4). Its rows are those of docs/simulation-fidelity.md (run
pytest with -s to see them, and the truth beside them).
"""

from __future__ import annotations

import numpy as np
import pytest
from fidelity_check import check

from cell.bench.fidelity import module as mx
from cell.bench.fidelity import table as fidelity

SEEDS = [0, 7]


@pytest.mark.parametrize("seed", SEEDS)
def test_hexapod_positioning(seed: int) -> None:
    runs = range(seed * fidelity.MODULE_RUNS, (seed + 1) * fidelity.MODULE_RUNS)
    results = [mx.hexapod_positioning(run) for run in runs]
    check(fidelity.positioning_rows(results))
    truth = np.array([r.truth_adjusted.position_m for r in results])
    released = np.array([r.truth_released.position_m for r in results])
    print(
        f"\ntruth after adjusting: median {np.median(truth) * 1e6:.0f} µm, max "
        f"{truth.max() * 1e6:.0f} µm, "
        f"{np.median([r.truth_adjusted.rotation_rad for r in results]) * 1e3:.2f} mrad; "
        f"after release: median {np.median(released) * 1e6:.0f} µm; second docking off by "
        f"{np.median([r.dock_truth_offsets_m[1] for r in results]) * 1e6:.0f} µm"
    )
    for r in results:
        assert r.iterations >= 2  # friction and the robot's errors need more than one step
        assert r.measured.position_m <= 50e-6
        assert r.dock_truth_offsets_m[1] < r.dock_truth_offsets_m[0]  # calibration helped
        # The truth is the tracker's and the calibration's errors away: tens of µm, not mm.
        assert r.truth_adjusted.position_m < 250e-6
        assert abs(r.truth_released.position_m - r.truth_adjusted.position_m) < 60e-6
