"""``cell bench sim`` and ``cell bench fidelity`` through the real command line."""

from __future__ import annotations

from typer.testing import CliRunner

from cell.cli import app


def test_bench_sim_prints_step_costs():
    result = CliRunner().invoke(app, ["bench", "sim", "--ticks", "10"], prog_name="cell")
    assert result.exit_code == 0, result.output
    assert "µs per 4 ms step" in result.output
    assert "MoveL in progress" in result.output


def test_bench_fidelity_refuses_an_unknown_device():
    result = CliRunner().invoke(app, ["bench", "fidelity", "--device", "laser"], prog_name="cell")
    assert result.exit_code == 2
    text = " ".join(result.output.replace("│", " ").split())  # unwrap the error box
    known = "ballbar, clamping, drill, module, robot, tracker"
    assert f"no fidelity rows for laser (known: {known})" in text
