"""The program's time law and the desired path it gives (seed 002, 3.3.1)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from cell.correction import Program
from tests.correction.paths import FEED_MPS, arc_program


def test_constant_feed_interpolates_linearly_in_time():
    program = Program(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.2, 0.0]]), 0.05)
    assert_allclose(program.point_times_s, [0.0, 2.0, 6.0])
    assert_allclose(program.positions_at([1.0, 4.0]), [[0.05, 0.0, 0.0], [0.1, 0.1, 0.0]])
    assert program.duration_s == pytest.approx(6.0)


def test_trapezoid_time_law_matches_its_speed_profile():
    program = arc_program(accel_mps2=2.0)
    t = np.linspace(0.0, program.duration_s, 2001)
    speed = np.linalg.norm(program.velocities_at(t), axis=1)
    # The arc length is the integral of the speed (an independent oracle of arc_at).
    corners = program.point_times_s
    for tk in (0.005, 0.3, program.duration_s - 0.004, program.duration_s):
        integral, _ = quad(
            lambda x: float(np.linalg.norm(program.velocities_at([x])[0])),
            0.0,
            tk,
            limit=400,
            points=corners[(corners > 0) & (corners < tk)],
        )
        assert program.arc_at(tk) == pytest.approx(integral, abs=1e-7)
    assert speed.max() == pytest.approx(FEED_MPS)
    assert_allclose(program.time_at_arc(program.arc_at(t)), t, atol=1e-9)
    ramp = FEED_MPS / 2.0
    assert program.duration_s == pytest.approx(program.length_m / FEED_MPS + ramp)


def test_desired_path_passes_through_the_points_at_their_times():
    program = arc_program()
    assert_allclose(program.positions_at(program.point_times_s), program.positions_m, atol=1e-12)


def test_orientation_is_slerped_along_each_segment():
    from scipy.spatial.transform import Rotation

    quats = Rotation.from_euler("z", [[0.0], [0.2], [0.2]]).as_quat(scalar_first=True)
    program = Program.from_points([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], 0.1, None, quats)
    R = program.rotations_at([0.5])[0]
    assert_allclose(R, Rotation.from_euler("z", 0.1).as_matrix(), atol=1e-12)


def test_program_refuses_repeated_points_and_bad_feed():
    with pytest.raises(ValueError, match="points 0 and 1 are at the same place"):
        Program(np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="positive speed"):
        Program(np.array([[0.0, 0, 0], [1, 0, 0]]), 0.0)
