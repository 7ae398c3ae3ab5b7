"""The payload model as the compensated approach's feed-forward (cell.controller.motion)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from cell.controller.context import PlantState
from cell.controller.motion import CompensatedMotion
from cell.geometry import Pose
from cell.learning.feedforward import Feedforward
from cell.learning.journal import samples_from_journal
from cell.learning.model import CompensationModel
from cell.learning.ridge import RidgeErrorModel
from cell.learning.samples import Region
from tests.controller.harness import MOVES, Cell

B = np.array([1.0, 0.5, 0.8])


def _model(
    center: np.ndarray = B,
    trained: np.ndarray | None = None,
    payloads: tuple[float, float] = (0.0, 5.0),
) -> CompensationModel:
    """e(x, η) = (0, 0, −0.1 mm/kg·η) + 0.01·(x − center): degree 1, exact."""
    coefficients = np.zeros((8, 3))
    # features: monomials of degree ≤ 1 in (x̃, ỹ, z̃) = (1, z, y, x) in itertools order,
    # then the same times η̃; scale 1 m, payload centre 0, scale 1 kg.
    coefficients[3, 0] = coefficients[2, 1] = coefficients[1, 2] = 0.01
    coefficients[4, 2] = -0.1e-3
    ridge = RidgeErrorModel(center.copy(), 1.0, 0.0, 1.0, 1, coefficients, 0.0)
    positions = np.array([B, B + np.array([0.01, 0, 0])]) if trained is None else trained
    region = Region(positions, *payloads, reach_m=0.02)
    return CompensationModel("ridge", ridge, region, {}, {}, name="test-model")


def _motion(payload: float | None) -> SimpleNamespace:
    notes: list[str] = []
    context = SimpleNamespace(
        feedforward=Feedforward(_model()),
        plant=PlantState(payload_kg=payload),
        note=lambda text, index: notes.append(text),
    )
    return SimpleNamespace(
        context=context, reference=Pose.from_quat(B.tolist(), [1, 0, 0, 0]), task_index=3,
        feedforward_m=None, notes=notes,
    )  # fmt: skip


def test_an_approach_through_the_model_takes_the_whole_correction() -> None:
    motion = _motion(3.0)
    target = CompensatedMotion._feedforward(motion, motion.reference, None)  # type: ignore[arg-type]
    # c + e(c) = B with e(c) = (0, 0, −0.3 mm) + 0.01·(c − B): c − B = 0.3 mm / 1.01 up.
    np.testing.assert_allclose(target.position - B, [0, 0, 0.3e-3 / 1.01], atol=1e-9)
    assert motion.feedforward_m == pytest.approx(0.3e-3 / 1.01, abs=1e-8)


def test_an_approach_by_the_law_takes_only_the_difference_to_where_it_stood() -> None:
    motion = _motion(3.0)
    here = Pose.from_quat((B + np.array([0.01, 0, 0])).tolist(), [1, 0, 0, 0])
    steer = Pose.from_quat((B + np.array([0, 0, 1e-3])).tolist(), [1, 0, 0, 0])
    target = CompensatedMotion._feedforward(motion, steer, here)  # type: ignore[arg-type]
    # The law removed e(here); what is left is e(B) − e(here) = −0.01·(−10 mm) in x.
    np.testing.assert_allclose(target.position - steer.position, [1e-4, 0, 0], atol=2e-6)


def test_a_refusal_or_no_declared_payload_leaves_the_approach_to_the_loop() -> None:
    for payload, words in ((7.0, "trained for payloads of 0.000 to 5.000 kg"), (None, "no tool")):
        motion = _motion(payload)
        target = CompensatedMotion._feedforward(motion, motion.reference, None)  # type: ignore[arg-type]
        assert target is motion.reference
        assert motion.feedforward_m is None
        assert len(motion.notes) == 1
        assert words in motion.notes[0]


def test_a_path_takes_its_corrections_at_once_for_a_real_time_loop() -> None:
    feedforward = Feedforward(_model())
    points = np.array([B, B + np.array([0.005, 0, 0])])
    path = feedforward.for_path(points, 1.0)
    np.testing.assert_allclose(path.at(0), feedforward.correction(B, 1.0), atol=1e-12)
    np.testing.assert_allclose(path.at(5), path.corrections_m[-1])


# MOVES's locations a and b (m, world); its run to b with the tool declared removed (0 kg).
A_M, B_M = np.array([4.0, -0.1, -0.25]), np.array([4.04, -0.06, -0.21])
UNLOADED = MOVES.replace(
    '<simulate action="mount-reflector" body="c2"/>',
    '<simulate action="mount-reflector" body="c2"/><simulate action="unmount-tool"/>',
).replace('<move id="back" to="a" point="c2" compensated="true"/>', "")


def _first_measured(tmp_path: Path, feedforward: Feedforward | None) -> tuple[Cell, Any]:
    cell = Cell(tmp_path / "runs")
    result = cell.run(cell.load(UNLOADED, tmp_path / "moves.xml"), feedforward=feedforward)
    return cell, result.report


def test_the_executor_shifts_the_approach_and_reports_and_journals_it(tmp_path: Path) -> None:
    """On the simulated cell of one seed (which has no such error), with and without the
    model e(x) = 0.01·(x − b): the first compensated approach, from a to b, lands shifted by
    0.01·(a − b)/1.01 (0.69 mm), the loop takes it out, and the report and the journal keep
    the declared load and the shift (what `samples_from_journal` learns from)."""
    model = _model(center=B_M, trained=np.array([A_M, B_M]), payloads=(0.0, 0.0))
    feedforward = Feedforward(model)
    plain, plain_report = _first_measured(tmp_path / "plain", None)
    cell, report = _first_measured(tmp_path / "fed", feedforward)
    try:
        assert plain_report.status == report.status == "completed", report.error
        assert plain_report.tasks[2].feedforward_m is None
        shift = 0.01 * (A_M - B_M) / 1.01
        moved = (
            cell.store.iterations(report.run_id, 2)[0].L.position
            - plain.store.iterations(plain_report.run_id, 2)[0].L.position
        )
        np.testing.assert_allclose(moved, shift, atol=20e-6)  # R at a is ~mm from a: 10 µm
        task = report.tasks[2]
        assert task.declared_payload_kg == 0.0
        assert task.feedforward_m == pytest.approx(np.linalg.norm(shift), rel=0.1)
        assert task.residual is not None
        assert task.residual.position_m <= 5e-5
        assert feedforward.refusals == []
        samples = samples_from_journal(cell.store, [report.run_id])
        assert set(samples.payloads_kg) == {0.0}
    finally:
        plain.close()
        cell.close()
