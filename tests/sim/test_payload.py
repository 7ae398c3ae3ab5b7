"""The payload's effect on the simulated KR6 reproduces seed 004's figure 4."""

from __future__ import annotations

import numpy as np
import pytest

from cell.learning.path import circumscribed_polygon, sides_for_gap
from devices.sim.payload import (
    KR6_ERROR_PARAMS,
    SEED_004_PAYLOADS_KG,
    SEED_004_TOOL_COG_M,
    Payload,
    PayloadChange,
    PayloadSchedule,
    payload_deflection,
)
from devices.sim.payload_cell import PayloadCell

CIRCLE_CENTER_M = (0.5, 0.0, 0.35)


def _errors(cell: PayloadCell, points: np.ndarray, mass_kg: float) -> np.ndarray:
    cell.set_payload(Payload(mass_kg, SEED_004_TOOL_COG_M))
    return np.array([(v.true - v.reported) for v in map(cell.visit, points)])


def test_heavier_payloads_deflect_more_by_about_0_2_mm_between_the_seeds_extremes() -> None:
    """Fig. 4: the heavier the payload, the larger the error; 1.177 → 4.197 kg ≈ 0.2 mm."""
    cell = PayloadCell(seed=4)
    points = circumscribed_polygon(CIRCLE_CENTER_M, 0.05)[::6]
    errors = {m: _errors(cell, points, m) for m in SEED_004_PAYLOADS_KG}
    light = errors[SEED_004_PAYLOADS_KG[0]]
    shifts = [np.linalg.norm(errors[m] - light, axis=1).mean() for m in SEED_004_PAYLOADS_KG]
    assert shifts == sorted(shifts)
    assert shifts[-1] == pytest.approx(0.2e-3, abs=0.05e-3)
    # The weight pulls the tool point down, the more the heavier.
    dz = [float((errors[m] - light)[:, 2].mean()) for m in SEED_004_PAYLOADS_KG]
    assert dz == sorted(dz, reverse=True)
    assert dz[-1] < -0.1e-3


def test_the_stepped_robot_deflects_as_the_virtual_joint_model_says() -> None:
    """The robot's statics against the closed form C·W = J·K⁻¹·Jᵀ·W at the same axes."""
    cell = PayloadCell(seed=1)
    robot = cell.robot
    point = circumscribed_polygon(CIRCLE_CENTER_M, 0.05)[0]
    light, heavy = Payload(1.0, (0.0, 0.0, 0.06)), Payload(4.0, (0.05, 0.0, 0.1))
    shift = []
    for payload in (light, heavy):
        cell.set_payload(payload)
        visit = cell.visit(point)
        shift.append(robot.true_flange_pose().position - robot.reported_flange_pose().position)
        del visit
    q = robot.joints_rad
    k = KR6_ERROR_PARAMS.stiffness_Nm_per_rad
    expected = payload_deflection(robot.nominal, q, k, heavy) - payload_deflection(
        robot.nominal, q, k, light
    )
    np.testing.assert_allclose(shift[1] - shift[0], expected, atol=0.1 * np.linalg.norm(expected))


def test_the_centre_of_gravity_counts() -> None:
    """The same mass further out (flange −x is away from the base at home) turns more."""
    cell = PayloadCell(seed=2)
    point = circumscribed_polygon(CIRCLE_CENTER_M, 0.05)[3]
    near, far = Payload(3.0, (0.0, 0.0, 0.02)), Payload(3.0, (-0.15, 0.0, 0.2))
    cell.set_payload(Payload(0.0))
    base = cell.visit(point).true
    cell.set_payload(near)
    d_near = np.linalg.norm(cell.visit(point).true - base)
    cell.set_payload(far)
    d_far = np.linalg.norm(cell.visit(point).true - base)
    assert d_far > 1.3 * d_near


def test_the_polygon_keeps_its_vertices_within_0_1_mm_of_the_circle() -> None:
    vertices = circumscribed_polygon(CIRCLE_CENTER_M, 0.05)
    n = sides_for_gap(0.05, 1e-4)
    assert len(vertices) == n == 50
    gap = np.linalg.norm(vertices - np.array(CIRCLE_CENTER_M), axis=1) - 0.05
    assert np.all(gap <= 1e-4 + 1e-12)
    assert np.all(gap > 0.0)
    # The sides touch the circle: the mid-point of each side lies on it.
    mids = 0.5 * (vertices + np.roll(vertices, -1, axis=0))
    np.testing.assert_allclose(np.linalg.norm(mids - CIRCLE_CENTER_M, axis=1), 0.05, atol=1e-12)


def test_a_schedule_changes_the_payload_every_8_steps() -> None:
    payloads = [Payload(m, SEED_004_TOOL_COG_M) for m in SEED_004_PAYLOADS_KG]
    schedule = PayloadSchedule.every(8, payloads, total_steps=50)
    masses = [schedule.at(step).mass_kg for step in range(50)]
    assert masses[:8] == [1.177] * 8
    assert masses[8:16] == [2.197] * 8
    assert masses[32:40] == [1.177] * 8
    assert len(schedule.changes) == 6


def test_a_bad_payload_is_refused() -> None:
    with pytest.raises(ValueError, match="mass must be ≥ 0 kg"):
        Payload(-1.0)
    with pytest.raises(ValueError, match="centre of gravity"):
        Payload(1.0, (0.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="increasing steps"):
        PayloadSchedule(Payload(1.0), (PayloadChange(8, Payload(2.0), "pick"),) * 2)
