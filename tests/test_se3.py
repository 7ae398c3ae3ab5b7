"""cell.se3 against scipy's `Rotation`, the independent oracle, near every branch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from cell.se3 import (
    invert_transform,
    matrix_from_quat_wxyz,
    matrix_from_rotvec,
    norm3,
    quat_wxyz_from_matrix,
    rotvec_from_matrix,
    transform_from_quat_wxyz,
    transform_from_rotvec,
)

seeds = st.integers(0, 2**32 - 1)
# Each branch of exp and log: the Taylor series, the plain formulas, and near a half turn.
angles = st.sampled_from([0.0, 1e-12, 1e-9, 1e-5, 9.9e-5, 1e-3, 0.5, 2.0, 3.0, math.pi - 1e-3])


def rotvec(rng: np.random.Generator, angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return axis / np.linalg.norm(axis) * angle


@settings(max_examples=300, deadline=None)  # a loaded machine is no reason to fail
@given(seeds, angles)
def test_matrix_from_rotvec_matches_scipy(seed: int, angle: float) -> None:
    v = rotvec(np.random.default_rng(seed), angle)
    assert_allclose(matrix_from_rotvec(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-14)


@settings(max_examples=300, deadline=None)  # a loaded machine is no reason to fail
@given(seeds, st.sampled_from([1e-9, 1e-5, 1e-3, 0.5, 2.0, math.pi - 1e-3, math.pi - 1e-8]))
def test_rotvec_from_matrix_matches_scipy(seed: int, angle: float) -> None:
    v = rotvec(np.random.default_rng(seed), angle)
    matrix = Rotation.from_rotvec(v).as_matrix()
    assert_allclose(rotvec_from_matrix(matrix), v, atol=1e-9, rtol=1e-9)
    assert_allclose(rotvec_from_matrix(matrix), Rotation.from_matrix(matrix).as_rotvec(), atol=1e-9)


def test_rotvec_from_matrix_of_the_identity_and_a_half_turn() -> None:
    assert_allclose(rotvec_from_matrix(np.eye(3)), np.zeros(3), atol=0.0)
    for axis in np.eye(3):
        assert_allclose(
            np.abs(rotvec_from_matrix(Rotation.from_rotvec(axis * math.pi).as_matrix())),
            axis * math.pi,
            atol=1e-12,
        )


def test_exp_and_log_are_inverse_on_random_rotations() -> None:
    rng = np.random.default_rng(0)
    for rotation in Rotation.random(500, random_state=rng):
        matrix = rotation.as_matrix()
        assert_allclose(matrix_from_rotvec(rotvec_from_matrix(matrix)), matrix, atol=1e-12)


def test_invert_transform_matches_numpy_inverse() -> None:
    rng = np.random.default_rng(0)
    for rotation, position in zip(
        Rotation.random(100, random_state=rng), rng.uniform(-5.0, 5.0, (100, 3)), strict=True
    ):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rotation.as_matrix(), position
        assert_allclose(invert_transform(T), np.linalg.inv(T), atol=1e-12)
        assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_transform_from_rotvec_rotates_then_translates() -> None:
    rng = np.random.default_rng(0)
    v, t = rng.normal(size=3), rng.normal(size=3)
    T = transform_from_rotvec(v, t)
    point = rng.normal(size=3)
    assert_allclose(T[:3, :3] @ point + T[:3, 3], Rotation.from_rotvec(v).apply(point) + t)
    assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0])


def test_quat_wxyz_from_matrix_matches_scipy_with_q0_non_negative() -> None:
    rng = np.random.default_rng(0)
    for rotation in Rotation.random(500, random_state=rng):
        q = np.array(quat_wxyz_from_matrix(rotation.as_matrix()))
        assert_allclose(q, rotation.as_quat(canonical=True, scalar_first=True), atol=1e-12)
        assert q[0] >= 0.0


@pytest.mark.parametrize(
    ("matrix", "expected"),
    [
        (np.eye(3), (1.0, 0.0, 0.0, 0.0)),  # trace 3
        (np.diag([1.0, -1.0, -1.0]), (0.0, 1.0, 0.0, 0.0)),  # each half turn: trace −1
        (np.diag([-1.0, 1.0, -1.0]), (0.0, 0.0, 1.0, 0.0)),
        (np.diag([-1.0, -1.0, 1.0]), (0.0, 0.0, 0.0, 1.0)),
    ],
)
def test_quat_wxyz_from_matrix_on_each_branch(matrix: np.ndarray, expected: tuple) -> None:
    assert quat_wxyz_from_matrix(matrix) == pytest.approx(expected, abs=1e-15)


def test_matrix_from_quat_wxyz_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for rotation in Rotation.random(500, random_state=rng):
        q = rotation.as_quat(scalar_first=True)
        assert_allclose(matrix_from_quat_wxyz(q), rotation.as_matrix(), atol=1e-12)
        assert_allclose(matrix_from_quat_wxyz(tuple(-q)), rotation.as_matrix(), atol=1e-12)


def test_norm3_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    for v in rng.normal(scale=1e3, size=(100, 3)):
        assert norm3(v) == pytest.approx(float(np.linalg.norm(v)), rel=1e-15)
    assert norm3(np.zeros(3)) == 0.0


def test_transform_from_quat_wxyz_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for rotation, position in zip(
        Rotation.random(100, random_state=rng), rng.uniform(-5.0, 5.0, (100, 3)), strict=True
    ):
        T = transform_from_quat_wxyz(tuple(rotation.as_quat(scalar_first=True)), tuple(position))
        assert_allclose(T[:3, :3], rotation.as_matrix(), atol=1e-12)
        assert_allclose(T[:3, 3], position)
        assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0])


def test_the_benchmark_times_every_conversion_against_scipy() -> None:
    from cell.bench.se3 import rows

    timed = rows(20)
    assert [name for name, _, _ in timed] == [
        "rotation vector → matrix",
        "matrix → rotation vector",
        "matrix → quaternion (wxyz)",
        "quaternion (wxyz) → matrix",
        "inverse of a rigid transform",
    ]
    assert all(ours > 0.0 and theirs > 0.0 for _, ours, theirs in timed)
