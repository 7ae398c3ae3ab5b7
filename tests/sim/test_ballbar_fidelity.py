"""The simulated Bath cell without feedback reproduces the seed's ballbar (Bath sec. 6, 9).

RMS, 95th percentile and best-fit radius of a 600 mm circle at 1000 mm/min (table 2,
fig. 18), and the reversal spike's height growing with the feed (fig. 31). One seed: a
circle at 1000 mm/min and arcs at 250 take about 450 s of simulated time.
"""

from __future__ import annotations

import pytest
from fidelity_check import check

from cell.bench.fidelity import ballbar as bx
from cell.bench.fidelity import table as fidelity


@pytest.mark.slow
def test_ballbar_without_feedback():
    check(fidelity.ballbar_fidelity_rows(bx.ballbar_no_feedback(0)))
