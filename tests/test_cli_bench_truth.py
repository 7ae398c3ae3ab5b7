"""The benchmarks of U(P), the averaging window and the clamp print their tables."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from cell.cli import app
from tests.test_task_limits import ADJUST_LINE, DOCK_LINE

runner = CliRunner()


def bench(*args: str) -> str:
    result = runner.invoke(app, ["bench", *args], prog_name="cell", env={"COLUMNS": "220"})
    assert result.exit_code == 0, result.output
    return result.stdout


def test_bench_uncertainty_lists_every_compensated_task() -> None:
    out = bench("uncertainty", "tasks/hexapod.xml")
    assert f"tasks/hexapod.xml:{DOCK_LINE}" in out  # the dock
    assert f"tasks/hexapod.xml:{ADJUST_LINE}" in out  # the adjust
    assert "56.4" in out  # U(P) at the capto, µm


def test_bench_window_marks_the_chosen_window() -> None:
    out = bench("window", "--sessions", "2", "--windows", "3")
    assert "1.5 ←" in out
    assert "choose_window: 1.5 s" in out


@pytest.mark.slow
def test_bench_clamp_compares_stiff_and_soft() -> None:
    out = bench("clamp", "--seeds", "1")
    assert "soft servo" in out
    assert "push, position" in out
