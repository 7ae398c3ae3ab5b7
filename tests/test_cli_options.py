"""The options every command spells the same way (`cell.cli.options`)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from cell.cli import app
from cell.cli.options import CellFile, rerun_options
from cell.dashboard.sinks import Sinks

RECORDING_COMMANDS = (["dashboard"], ["execute"])


def _command(seen: list[Sinks]) -> typer.Typer:
    command_app = typer.Typer()

    @command_app.command()
    @rerun_options(save_help="save here", serve_help="serve")
    def record(rerun: Sinks, cell_file: CellFile = None) -> None:
        seen.append(rerun)

    return command_app


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["--save", "run.rrd", "--serve"],
        ["--spawn", "--url", "rerun+http://10.0.0.9:9876/proxy"],
        ["--serve", "--bind", "0.0.0.0", "--grpc-port", "9000", "--web-port", "9001"],
    ],
)
def test_a_command_gets_the_sinks_and_hands_them_on_as_the_same_options(args: list[str]) -> None:
    seen: list[Sinks] = []
    assert CliRunner().invoke(_command(seen), args).exit_code == 0
    assert CliRunner().invoke(_command(seen), seen[0].arguments()).exit_code == 0
    first, again = seen
    assert first == again
    if "--save" in args:
        assert first.save == Path("run.rrd")


@pytest.mark.parametrize("command", RECORDING_COMMANDS)
def test_every_recording_command_spells_the_sinks_the_same_way(command: list[str]) -> None:
    result = CliRunner().invoke(app, [*command, "--help"], prog_name="cell", env={"COLUMNS": "200"})
    assert result.exit_code == 0
    for option in ("--save", "--serve", "--spawn", "--url", "--bind", "--grpc-port", "--web-port"):
        assert re.search(rf"{option}\b", result.output), option
    assert "--viewer" not in result.output
    assert "--rerun" not in result.output
    assert "no-serve" not in result.output  # a flag, not a --serve/--no-serve pair


CELL_COMMANDS = [
    ["execute"], ["dashboard"], ["validate"], ["agent"], ["estop"], ["sim"], ["bench", "adjust"],
    ["bench", "ballbar"], ["bench", "drill-grid"], ["bench", "realtime"],
]  # fmt: skip


@pytest.mark.parametrize("command", CELL_COMMANDS)
def test_every_command_that_reads_a_cell_description_calls_it_cell(command: list[str]) -> None:
    result = CliRunner().invoke(app, [*command, "--help"], prog_name="cell", env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert re.search(r"--cell\s+TOML\s+the cell description", result.output)
    assert "--cell-file" not in result.output
