"""The optical CMM (seed 002's C-track): 30 Hz, σ = 0.05 mm per coordinate."""

from __future__ import annotations

import numpy as np
import pytest

from cell.geometry import Pose
from devices.sim.cmm import CTRACK
from devices.sim.tracker import SimTracker, tracker_spec


def test_ctrack_is_a_tracker_model_of_the_cell_description():
    assert tracker_spec("C-track") is CTRACK
    assert CTRACK.sample_rate_hz == 30.0
    assert CTRACK.dof == 6


def test_ctrack_noise_is_the_seeds_sigma_moving_or_still():
    """Sample-to-sample spread: σ = 0.05 mm per coordinate (seed 2.2.2), at any speed."""
    target = Pose.from_quat([2.4, 0.1, -0.4], [0.7071068, 0.0, -0.7071068, 0.0])  # z to the CMM
    for speed in (0.0, 0.03):
        cmm = SimTracker(CTRACK, seed=3)
        samples = []
        for k in range(3000):
            t = k / 30.0
            reading = cmm.sample(t, target, np.array([0.0, speed, 0.0]))
            assert reading.ok
            assert reading.pose is not None
            samples.append(reading.pose.position)
        spread = np.std(np.array(samples), axis=0)
        assert spread == pytest.approx(np.full(3, 0.05e-3), rel=0.06)


def test_ctrack_noise_seed_keeps_the_session_bias():
    target = Pose.from_quat([2.4, 0.1, -0.4], [0.7071068, 0.0, -0.7071068, 0.0])

    def mean(noise_seed):
        cmm = SimTracker(CTRACK, seed=3, noise_seed=noise_seed)
        positions = [cmm.sample(k / 30.0, target).pose.position for k in range(3000)]
        return np.mean(positions, axis=0)

    assert np.abs(mean(1) - mean(2)).max() < 5e-6  # the bias is the session's
    assert np.abs(mean(1) - target.position).max() > 5e-6  # and there is one


def test_the_ctrack_datasheet_is_the_model_the_simulated_ctrack_samples():
    """U(P) of a task in the machining cell is taken at what the C-track really does."""
    from cell.uncertainty import datasheet
    from devices.sim.tracker import uncertainty_model

    stated = uncertainty_model(CTRACK).model_dump(exclude={"source"})
    assert stated == datasheet("C-track").model_dump(exclude={"source"})
