"""The simulated IRB4400 reproduces the thesis's measurements (thesis 5.1.1, 1.1.1).

Each test runs the thesis's experiment on the simulated robot and prints its
figure beside the source's (run pytest with -s to see them). Two seeds: the
figures must hold for any robot the seed draws, not for one lucky robot.
"""

from __future__ import annotations

import numpy as np
import pytest

from cell.bench.fidelity import robot as rx
from cell.bench.fidelity import table as fidelity

SEEDS = [0, 7]


def check(rows: list[fidelity.FidelityRow]) -> None:
    for row in rows:
        print(f"\n{row}")
    failed = [str(row) for row in rows if not row.passed]
    assert not failed, "\n".join(failed)


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_line(seed):
    result = rx.straight_line(seed)
    check(fidelity.straight_line_rows(result))
    # Fig. 5.3's axis spans −0.5 to 0.4 mm: both detrended curves stay within it.
    assert np.abs(result.x_dev_m).max() < 0.5e-3
    assert np.abs(result.z_dev_m).max() < 0.5e-3


@pytest.mark.parametrize("seed", SEEDS)
def test_axis1_backlash(seed):
    result = rx.axis1_backlash(seed)
    check(fidelity.backlash_rows(result))
    # "quite constant and not depending on the amount moved": the points after small
    # (0.01°) steps and after large (0.05°-1°) excursions agree within 0.001°.
    small = slice(0, 20)
    large = slice(20, None)
    for moved_up in (True, False):
        a = result.difference_rad[small][result.moved_positive[small] == moved_up].mean()
        b = result.difference_rad[large][result.moved_positive[large] == moved_up].mean()
        assert abs(np.degrees(a - b)) < 0.001


@pytest.mark.parametrize("seed", SEEDS)
def test_relative_resolution(seed):
    result = rx.relative_resolution(seed)
    check(fidelity.resolution_rows(result))
    # Steps are lost, never invented: the flange ends within one step of the command.
    assert abs(result.total_realised_m - result.total_commanded_m) < 1.5 * result.step_m


@pytest.mark.parametrize("seed", SEEDS)
def test_absolute_error(seed):
    result = rx.absolute_error(seed)
    assert len(result.targets) > 60
    check(fidelity.absolute_error_rows(result))
