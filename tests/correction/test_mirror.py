"""The corrected program: same points, each moved against the smoothed error at its time."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.correction import (
    Deviation,
    Program,
    by_pause,
    deviation,
    identify_response,
    mirror,
    newton,
    path_frames,
    smooth,
)
from tests.correction.paths import SIGMA_M, arc_program, measure


def _error(tau):
    """A smooth error of a few mm, like seed table 2 (m)."""
    s = np.clip(tau / 16.0, 0.0, 1.0)[:, None]
    return np.array([-0.08e-3, 2.3e-3, 0.8e-3]) + s * np.array([0.1e-3, 0.2e-3, -0.1e-3])


def test_corrected_program_keeps_exactly_the_original_points():
    program = arc_program(n_points=40)
    t, p = measure(program, _error, seed=7)
    sync = by_pause(t, p, program)
    error = smooth(deviation(t, p, program, sync.t0_s), SIGMA_M)
    corrected = mirror(program, error)
    assert corrected.n_points == program.n_points == 40
    assert corrected.speed_mps == program.speed_mps
    moved = corrected.positions_m - program.positions_m
    assert_allclose(moved, -_error(program.point_times_s), atol=0.05e-3)  # sync ± 1 ms


def test_mirror_moves_each_point_by_the_error_at_its_time():
    program = arc_program(n_points=10, accel_mps2=None)
    t = np.linspace(0.0, program.duration_s, 400)
    e = np.column_stack([1e-3 * t, -2e-3 + 0 * t, 0.5e-3 * t])
    error = smooth(Deviation(t, e), SIGMA_M, method="raw")
    corrected = mirror(program, error)
    tk = program.point_times_s
    expected = program.positions_m - np.column_stack([1e-3 * tk, -2e-3 + 0 * tk, 0.5e-3 * tk])
    assert_allclose(corrected.positions_m, expected, atol=1e-12)


def test_rotations_are_mirrored_too():
    program = Program.from_points(
        [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], 0.02, None, [[0, 1, 0, 0]] * 3
    )
    t = np.linspace(0.0, program.duration_s, 300)
    rot = np.tile([1e-3, 0.0, -2e-3], (len(t), 1))
    error = smooth(Deviation(t, np.zeros((len(t), 3)), rot), SIGMA_M, sigma_rad=1e-4)
    corrected = mirror(program, error)
    assert program.rotations is not None
    assert corrected.rotations is not None
    for R0, R1 in zip(program.rotations, corrected.rotations, strict=True):
        turn = Rotation.from_matrix(R1 @ R0.T).as_rotvec()
        assert_allclose(turn, [-1e-3, 0.0, 2e-3], atol=1e-9)


def test_second_run_is_measured_against_the_original_points():
    """After a perfect correction the robot is on the original path: no error is left."""
    program = arc_program()
    corrected = program.with_points(program.positions_m - 2e-3, None)
    t = np.linspace(0.0, corrected.duration_s, 500)
    # The robot runs the corrected points 2 mm off: it lands on the original ones.
    measured = corrected.positions_at(t) + 2e-3
    result = deviation(t, measured, corrected, 0.0, target=program)
    assert np.abs(result.position_m).max() < 1e-9


def test_newton_closes_what_a_changed_force_leaves_after_the_first_pass():
    """E(u) = E0 + M·u in the path frame (a force that grows with the engagement): the
    seed's second pass leaves (I − M)² of E0, the identified one leaves nothing."""
    program = arc_program()
    frames = path_frames(program)
    M = np.array([[1.0, 0.15, 0.0], [0.0, 1.2, 0.0], [0.0, 0.05, 1.0]])  # tangent, normal, axis
    s = np.linspace(0.0, 1.0, program.n_points)
    e0 = np.column_stack([2.3e-3 - 0.3e-3 * s, -0.5e-3 + 1.3e-3 * s, 0.6e-3 * s**2])

    def measured_error(u_world):
        u = np.einsum("nji,nj->ni", frames, u_world)
        return np.einsum("nij,nj->ni", frames, e0 + u @ M.T)

    d1 = measured_error(np.zeros((program.n_points, 3)))
    u1 = -d1
    d2 = measured_error(u1)
    M_hat = identify_response(u1, d1, d2, frames, ridge=1e-6)
    assert_allclose(M_hat, M, atol=0.02)
    times = program.point_times_s
    error2 = smooth(Deviation(times, d2), SIGMA_M, method="raw")
    first = program.with_points(program.positions_m + u1, None)
    plain = mirror(first, error2)
    identified = newton(first, program, error2, M_hat, frames)
    left_plain = measured_error(plain.positions_m - program.positions_m)
    left_newton = measured_error(identified.positions_m - program.positions_m)
    assert np.abs(left_newton).max() < 0.02 * np.abs(left_plain).max()
    assert np.abs(left_plain).max() > 1e-5
