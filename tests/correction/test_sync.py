"""Synchronisation recovers a known shift (seed 002, 3.3.1): by the pause and by correlation."""

from __future__ import annotations

import numpy as np
import pytest

from cell.correction import CorrectionError, by_correlation, by_pause
from tests.correction.paths import arc_program, measure


@pytest.mark.parametrize("t0", [2.0, 2.0123, 2.031])
def test_pause_finds_the_start_of_motion_within_a_millisecond(t0):
    program = arc_program()
    t, p = measure(program, t0_s=t0, seed=3)
    result = by_pause(t, p, program)
    assert result.t0_s == pytest.approx(t0, abs=1e-3)
    assert result.noise_m == pytest.approx(0.05e-3, rel=0.3)
    assert result.residual_m < 0.1e-3


def test_pause_is_not_fooled_by_a_static_error():
    program = arc_program()
    static = np.array([0.8e-3, -1.2e-3, 0.5e-3])
    t, p = measure(program, lambda tau: np.broadcast_to(static, (len(tau), 3)), seed=4)
    assert by_pause(t, p, program).t0_s == pytest.approx(2.0123, abs=1e-3)


def test_correlation_finds_the_shift_under_a_slowly_varying_error():
    program = arc_program()

    def error(tau):
        ramp = np.clip(tau / program.duration_s, 0.0, 1.0)[:, None]
        return np.array([0.4e-3, 1.5e-3, -0.3e-3]) + ramp * np.array([0.0, 0.6e-3, 0.2e-3])

    t, p = measure(program, error, t0_s=5.4321, seed=5)
    result = by_correlation(t, p, program)
    assert result.t0_s == pytest.approx(5.4321, abs=5e-3)
    assert result.correlation > 0.99
    assert result.residual_m > 1e-3  # the robot's error stays in the position residual
    assert result.residual_mps is not None


def test_pause_refuses_a_measurement_that_starts_moving():
    program = arc_program()
    t, p = measure(program, pause_before_s=0.2)
    with pytest.raises(CorrectionError, match="must see the program's pause"):
        by_pause(t, p, program)
