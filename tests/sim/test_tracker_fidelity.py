"""The simulated trackers reproduce thesis 5.2 (figs. 5.9-5.10), table 5.5 and Bath sec. 2.

Each test runs the experiment of `cell.bench.fidelity.tracker` and checks its rows of
docs/simulation-fidelity.md (run pytest with -s to see them). Two seeds: each is a fresh
block of tracker sessions.
"""

from __future__ import annotations

import numpy as np
import pytest
from fidelity_check import check

from cell.bench.fidelity import table as fidelity
from cell.bench.fidelity import tracker as tx
from devices.sim.tracker import ION, LTD800

SEEDS = [0, 7]


@pytest.mark.parametrize("seed", SEEDS)
def test_stability_at_4m(seed: int) -> None:
    result = tx.stability_at_4m(seed)
    check(fidelity.stability_rows(result))
    # Fig. 5.9's axes span ±0.03 mm and ±0.025°: no session strays far beyond them.
    assert result.position_peak_m.max() < 0.045e-3
    assert np.degrees(result.angle_peak_rad.max()) < 0.035


@pytest.mark.parametrize("seed", SEEDS)
def test_averaging(seed: int) -> None:
    result = tx.averaging(seed)
    check(fidelity.averaging_rows(result))
    # Longer windows help ever less, relative to σ/√N: the noise is correlated.
    assert result.coloured[1] > result.coloured[0]


@pytest.mark.parametrize("seed", SEEDS)
def test_absolute_accuracy(seed: int) -> None:
    cases = [(4.0, 0.0), (8.0, 0.0), (4.0, 0.005), (8.0, 0.005), (4.0, 0.05), (8.0, 0.05)]
    results = [tx.two_sigma(LTD800, d, v, seed) for d, v in cases]
    ion = tx.two_sigma(ION, 4.0, 0.0, seed)
    check([*fidelity.accuracy_rows(results), *fidelity.ion_rows(ion)])
    # Repeatability is better than absolute accuracy: the bias dominates a static sample.
    static = results[0].position_2sigma_m
    assert static[1] > 2.0 * 2.0 * 8.5e-6  # more than the 8 s spread alone would give
