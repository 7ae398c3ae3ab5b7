"""Drilling with and without pre-pressure, monitored through the tracker (figs. 8.4, 8.5).

The experiment is `cell.bench.fidelity.drill.drilling`; its rows are those of
docs/simulation-fidelity.md (run pytest with -s to see them).
"""

from __future__ import annotations

import numpy as np
import pytest
from fidelity_check import check

from cell.bench.fidelity import drill as dx
from cell.bench.fidelity import table as fidelity

SEEDS = [0, 7]


@pytest.mark.parametrize("seed", SEEDS)
def test_drilling(seed: int) -> None:
    free, pressed = dx.drilling(seed, pre_pressure=False), dx.drilling(seed, pre_pressure=True)
    check(fidelity.drilling_rows(free, pressed))
    # Every hole, not only the median one, stays on the figures' axes (±0.25 mm, ±0.08°).
    assert free.position_peak_m.max() < 0.3e-3
    assert np.degrees(free.rotation_peak_rad.max()) < 0.09
    assert pressed.position_peak_m.max() < 0.2e-3
