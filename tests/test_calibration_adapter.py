"""The reflector adapter's fit: indexed poses determine 4 of its 6 DOF; the Capto's face and
flats, probed with the ball, determine the rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.calibration import CalibrationError
from cell.calibration.adapter import PARAMETERS, fit_reflector_adapter, index_rotation
from cell.calibration.fit import BALL_PRISM_RADIUS_M
from cell.geometry import Pose, pose_error

R = BALL_PRISM_RADIUS_M
W_FLAT = 0.022
ANGLES = (math.pi / 2, math.pi / 2 + 2 * math.pi / 3, math.pi / 2 + 4 * math.pi / 3)
NOMINAL = Pose.from_quat([0.06, 0.0, 0.03], [0.7071068, 0.0, 0.7071068, 0.0])


def truth(rng: np.random.Generator) -> tuple[Pose, Pose]:
    """A capto 4 m from the tracker and an adapter off its nominal by 0.1 mm / 0.9 mrad."""
    C = Pose.from_rotvec(np.array([4.0, 0.3, -0.3]) + rng.normal(0, 0.05, 3), rng.normal(0, 1, 3))
    A = NOMINAL @ Pose.from_rotvec(rng.normal(0.0, 0.1e-3, 3), rng.normal(0.0, 0.9e-3, 3))
    return C, A


def surface_points(C: Pose, rng: np.random.Generator, noise_m: float = 0.0):
    face_local = [
        [0.022 * math.cos(a), 0.022 * math.sin(a), R] for a in np.linspace(0, 2 * math.pi, 8, False)
    ]
    face = C.apply(np.array(face_local))
    flats = {}
    for j, angle in enumerate(ANGLES):
        n = np.array([math.cos(angle), math.sin(angle), 0.0])
        t = np.array([-math.sin(angle), math.cos(angle), 0.0])
        local = [(W_FLAT + R) * n + s * t + [0, 0, 0.01] for s in (-0.012, 0.0, 0.012)]
        flats[j] = C.apply(np.array(local))
    if noise_m:
        face = face + rng.normal(0, noise_m, face.shape)
        flats = {j: p + rng.normal(0, noise_m, p.shape) for j, p in flats.items()}
    return face, flats


def poses(C: Pose, A: Pose, indexes: list[int]) -> list[tuple[int, Pose]]:
    return [(k, C @ Pose.from_matrix(index_rotation(k, 3)) @ A) for k in indexes]


def test_a_screw_about_the_capto_axis_commutes_with_every_index() -> None:
    rng = np.random.default_rng(1)
    C, A = truth(rng)
    Z = Pose.from_rotvec([0.0, 0.0, 0.004], [0.0, 0.0, 0.3])  # along and about capto z
    other = Pose.from_rotvec([0.004, 0.0, 0.0], [0.0, 0.3, 0.0])
    for k in range(3):
        turn = Pose.from_matrix(index_rotation(k, 3))
        seen = C @ turn @ A
        same = (C @ Z.inv()) @ turn @ (Z @ A)
        changed = (C @ other.inv()) @ turn @ (other @ A)
        assert pose_error(seen, same).position_m < 1e-12
        assert pose_error(seen, same).rotation_rad < 1e-12
        if k:
            assert pose_error(seen, changed).position_m > 1e-3


def test_indexed_poses_alone_leave_exactly_the_turn_about_and_offset_along_the_axis() -> None:
    rng = np.random.default_rng(2)
    C, A = truth(rng)
    data = poses(C, A, [0, 1, 2])
    with pytest.raises(CalibrationError, match="do not determine") as raised:
        fit_reflector_adapter(data, initial_adapter=NOMINAL)
    assert "adapter.z" in str(raised.value) or "adapter.rz" in str(raised.value)
    # The Jacobian at the truth has rank 10 of 12, and its null space is spanned by
    # (capto, adapter) moving by (−Z, +Z) for Z about and along the axis.
    from cell.calibration import adapter as module

    captured = {}

    def capture(residuals, x0, names, rotation_slices, what):
        captured["f"] = residuals
        raise CalibrationError("captured")

    original = module.solve
    module.solve = capture
    try:
        with pytest.raises(CalibrationError, match="captured"):
            fit_reflector_adapter(data, initial_adapter=A)  # start at the truth
    finally:
        module.solve = original
    f, h = captured["f"], 1e-7
    J = np.column_stack([(f(h * e) - f(-h * e)) / (2 * h) for e in np.eye(12)])
    singular = np.linalg.svd(J, compute_uv=False)
    assert np.sum(singular > 1e-6 * singular[0]) == 10
    for axis in ("z", "rz"):
        direction = np.zeros(12)
        direction[PARAMETERS.index(f"capto.{axis}")] = -1.0
        direction[PARAMETERS.index(f"adapter.{axis}")] = 1.0
        assert np.linalg.norm(J @ direction) < 1e-6 * np.linalg.norm(J, 2)


def test_face_and_three_flats_with_one_pose_recover_the_adapter() -> None:
    rng = np.random.default_rng(3)
    C, A = truth(rng)
    face, flats = surface_points(C, rng)
    fit = fit_reflector_adapter(poses(C, A, [0]), face, flats, initial_adapter=NOMINAL)
    error = pose_error(A, fit.T_capto_reflector)
    assert error.position_m < 1e-9
    assert error.rotation_rad < 1e-9
    assert pose_error(C, fit.T_world_capto).position_m < 1e-9


def test_indexes_with_the_face_and_one_flat_recover_the_adapter() -> None:
    rng = np.random.default_rng(4)
    C, A = truth(rng)
    face, flats = surface_points(C, rng)
    fit = fit_reflector_adapter(poses(C, A, [0, 1]), face, {0: flats[0]}, initial_adapter=NOMINAL)
    assert pose_error(A, fit.T_capto_reflector).position_m < 1e-9
    with pytest.raises(CalibrationError, match="do not determine"):
        fit_reflector_adapter(poses(C, A, [0]), face, {0: flats[0]}, initial_adapter=NOMINAL)


def test_with_tracker_noise_the_error_lies_within_the_stated_uncertainty() -> None:
    """Over 200 noisy trials, each of A's six parameters is within 2σ (its k = 2
    uncertainty) in about 95 % of them."""
    rng = np.random.default_rng(5)
    sigma_p, sigma_r, sigma_point = 8e-6, 1.1e-4, 8e-6
    inside, trials = np.zeros(6), 200
    for _ in range(trials):
        C, A = truth(rng)
        face, flats = surface_points(C, rng, sigma_point)
        ((k, W),) = poses(C, A, [0])
        W = W @ Pose.from_rotvec([0.0, 0.0, 0.0], rng.normal(0, sigma_r, 3))
        W = Pose(W.rotation, W.position + rng.normal(0, sigma_p, 3))
        fit = fit_reflector_adapter(
            [(k, W)],
            face,
            flats,
            initial_adapter=NOMINAL,
            sigma_position_m=sigma_p,
            sigma_rotation_rad=sigma_r,
            sigma_point_m=sigma_point,
        )
        std_p, std_r = fit.adapter_std()
        delta = fit.T_capto_reflector @ A.inv()  # a left perturbation: in the capto's axes
        error_p, error_r = delta.position, delta.rotation.as_rotvec()
        inside += np.concatenate([np.abs(error_p) <= 2 * std_p, np.abs(error_r) <= 2 * std_r])
    coverage = inside / trials
    assert np.all(coverage > 0.88), coverage
    assert np.all(coverage < 0.995), coverage


def test_bad_input_is_refused_with_a_reason() -> None:
    with pytest.raises(CalibrationError, match="at least one 6DOF pose"):
        fit_reflector_adapter([], initial_adapter=NOMINAL)
    with pytest.raises(CalibrationError, match="index 5"):
        fit_reflector_adapter([(5, NOMINAL)], initial_adapter=NOMINAL)
    with pytest.raises(CalibrationError, match="no flat 4"):
        fit_reflector_adapter(
            [(0, NOMINAL)], np.zeros((3, 3)), {4: np.zeros((2, 3))}, initial_adapter=NOMINAL
        )
