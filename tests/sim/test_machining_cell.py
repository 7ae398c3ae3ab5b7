"""The machining cell deflects as seed 002's did, and a correction changes the force (4.2)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.bench import mirror as bench
from cell.celldesc import load_cell
from cell.correction import by_pause, deviation, error_stats
from devices.sim.truth import resolve_truth


@pytest.fixture(scope="module")
def setup():
    cell = load_cell(bench.CELL_FILE)
    chain = bench.nominal_chain(cell)
    chain = bench.Chain(resolve_truth(cell).T_world_base, chain.T_flange_tcp, chain.T_reflector_tcp)
    program = bench.contour_program(cell)
    raw = bench.run_program(cell, chain, program, noise_seed=1)
    return cell, chain, program, raw


def test_raw_path_deviates_by_millimetres_as_in_table_2(setup):
    """Seed table 2: mean error vector 2.484 mm, most of it along the feed."""
    _, _, program, raw = setup
    stats = error_stats(raw.true_error(program))
    assert 2.0e-3 < stats.mean_norm_m < 3.2e-3
    tangent = program.tangents()[program.n_points // 2]
    assert abs(stats.mean_m @ tangent) > 0.9 * stats.mean_norm_m
    active = raw.force_N[raw.force_N > 1.0]
    assert np.median(active) == pytest.approx(np.hypot(90.0, 46.0), rel=0.1)


def test_deflection_is_repeatable(setup):
    cell, chain, program, raw = setup
    again = bench.run_program(cell, chain, program, noise_seed=2)
    difference = again.truth_m - raw.truth_m[: len(again.truth_m)]
    assert np.abs(difference).max() < 1e-6


def _cutting_force(run: bench.MachiningRun) -> float:
    """The mean force over the machining part."""
    t0 = by_pause(run.t_s, run.measured_m, run.program).t0_s
    start, end = run.program.cut_times_s
    inside = (run.truth_t_s - t0 >= start) & (run.truth_t_s - t0 <= end)
    return float(run.force_N[inside].mean())


def test_first_correction_changes_the_force_and_leaves_that_much(setup):
    """The corrected path engages the material differently: the force, the deflection and
    the error change, so the seed's first correction is incomplete (4.2)."""
    cell, chain, program, raw = setup
    first = bench.process(raw, program, "zones", 0.05e-3)
    corrected = bench.run_program(cell, chain, bench.mirror(program, first.error), noise_seed=3)
    before, after = _cutting_force(raw), _cutting_force(corrected)
    assert abs(after - before) / before > 0.01
    tangent = program.tangents()[program.n_points // 2]
    true_raw = raw.true_error(program)
    lag = -error_stats(true_raw).mean_m @ tangent  # behind the program: along −tangent
    left = -error_stats(corrected.true_error(program)).mean_m @ tangent
    t0 = by_pause(raw.t_s, raw.measured_m, program).t0_s
    measured = deviation(raw.t_s, raw.measured_m, program, t0).position_m
    bias = -(measured.mean(axis=0) - true_raw.mean(axis=0)) @ tangent  # the CMM's own
    assert lag > 2e-3
    # What the first correction leaves along the path: the lag's change with the force,
    # and the bias of the measurement it was computed from.
    assert left == pytest.approx(lag * (after - before) / before - bias, abs=0.02e-3)
