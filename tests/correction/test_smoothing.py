"""Zone-wise linear regression and the seed's choice of zones (seed 002, 3.3.3, fig. 8)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cell.correction import CorrectionError, choose_zones, fit_zones
from tests.correction.paths import SIGMA_M


def _signal(t):
    """A deviation like the seed's fig. 7: 2.2 → 2.4 mm with a slow wave (m)."""
    return 2.2e-3 + 0.2e-3 * t / t[-1] + 0.05e-3 * np.sin(2 * np.pi * t / 6.0)


def test_zone_fit_is_least_squares_per_zone():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 12.0, 370))
    y = _signal(t) + rng.normal(0.0, SIGMA_M, t.shape)
    fit = fit_zones(t, y, 8)
    bounds = np.linspace(0, len(t), 9).round().astype(int)
    squares = 0.0
    for z in range(8):
        tz, yz = t[bounds[z] : bounds[z + 1]], y[bounds[z] : bounds[z + 1]]
        slope, intercept = np.polyfit(tz, yz, 1)  # the oracle
        assert fit.slope[z] == pytest.approx(slope, rel=1e-9, abs=1e-12)
        assert fit.intercept[z] == pytest.approx(intercept, rel=1e-9, abs=1e-12)
        assert_allclose(fit(tz), intercept + slope * tz, atol=1e-12)
        squares += float(np.sum((yz - (intercept + slope * tz)) ** 2))
    assert fit.rms == pytest.approx(np.sqrt(squares / len(t)))
    assert fit.counts.sum() == len(t)


@pytest.mark.parametrize("seed", range(5))
def test_zone_choice_meets_n40_and_rms_near_sigma(seed):
    """370 samples at 30 Hz as in the seed (4.1): the choice keeps ≥ 40 points per zone
    and an RMS within σ ± 0.01 mm, and the lines follow the true error."""
    rng = np.random.default_rng(seed)
    t = np.arange(370) / 30.0
    truth = _signal(t)
    choice = choose_zones(t, truth + rng.normal(0.0, SIGMA_M, t.shape), SIGMA_M)
    assert choice.met
    assert choice.points_per_zone >= 40
    assert abs(choice.rms - SIGMA_M) <= 0.01e-3
    # The rule lets through a systematic part of at most √((σ + 0.01)² − σ²) ≈ 0.033 mm.
    assert np.sqrt(np.mean((choice.fit(t) - truth) ** 2)) < 0.035e-3
    assert [trial.n_zones for trial in choice.trials] == list(range(1, choice.n_zones + 1))


def test_zone_choice_adds_zones_until_the_rms_reaches_sigma():
    """A wave one zone cannot follow needs more zones; a line needs one."""
    rng = np.random.default_rng(1)
    t = np.arange(370) / 30.0
    noise = rng.normal(0.0, SIGMA_M, t.shape)
    line = choose_zones(t, 1e-3 + 1e-5 * t + noise, SIGMA_M)
    wave = choose_zones(t, 0.3e-3 * np.sin(2 * np.pi * t / 8.0) + noise, SIGMA_M)
    assert line.n_zones == 1
    assert wave.n_zones > 2
    assert wave.trials[0].rms > SIGMA_M + 0.01e-3


def test_zone_choice_says_when_no_count_represents_the_path():
    """A wave faster than 40-point zones can follow: the lowest RMS, flagged."""
    rng = np.random.default_rng(2)
    t = np.arange(370) / 30.0
    y = 0.5e-3 * np.sin(2 * np.pi * t / 1.0) + rng.normal(0.0, SIGMA_M, t.shape)
    choice = choose_zones(t, y, SIGMA_M)
    assert not choice.met
    assert choice.points_per_zone >= 40
    assert choice.rms == min(trial.rms for trial in choice.trials)


def test_zone_choice_refuses_too_few_points_and_a_bad_sigma():
    t = np.arange(30) / 30.0
    with pytest.raises(CorrectionError, match="cannot make one zone of 40"):
        choose_zones(t, np.zeros(30), SIGMA_M)
    with pytest.raises(CorrectionError, match="σ must be positive"):
        choose_zones(np.arange(100.0), np.zeros(100), 0.0)
