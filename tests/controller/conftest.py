"""Fixtures of the controller's tests: a store that tasks/calibrate.xml filled, once."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.controller.harness import TASKS, Cell


@pytest.fixture(scope="session")
def calibrated_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A runs folder whose store holds every calibration of tasks/calibrate.xml for the
    default cell (seed 7), measured in the in-process simulated cell. Copy it with
    `harness.calibrated_copy`; the simulated cell of the same seed is the same cell."""
    folder = tmp_path_factory.mktemp("calibrated") / "runs"
    cell = Cell(folder)
    result = cell.run(cell.load(TASKS / "calibrate.xml"), allow_nominal=False)
    assert result.report.status == "completed", result.report.error
    cell.close()
    return folder
