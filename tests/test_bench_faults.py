"""cell bench faults' parts that need no cell: a message of every kind to flood with, and
the tables of a half run."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

import cell.protocol as p
from cell.bench.faults import FaultRow, FloodRow, _example, _tables, main


def test_every_command_has_a_valid_request_to_flood_with() -> None:
    """A new command without an example would end the bench mid-run (the streams are
    flooded with a sample the bench takes from the running cell)."""
    models = [command.request for command in p.COMMANDS.values()]
    models += [request for request, _ in p.SIM_COMMANDS.values()]
    for model in models:
        message = _example(model)
        assert type(message) is model
        assert model.model_validate(message.model_dump()) == message
        assert p.encode(message)


def test_a_half_run_prints_only_its_table() -> None:
    out = io.StringIO()
    _tables(Console(file=out, width=200), [FaultRow("tracker/t1 SIGSTOP", 0.15, 0.2, 0.018)], [])
    assert "Faults:" in out.getvalue()
    assert "Floods:" not in out.getvalue()
    out = io.StringIO()
    _tables(Console(file=out, width=200), [], [FloodRow("stream", "cell/lab/estop", 2.0)])
    assert "Floods:" in out.getvalue()
    assert "Faults:" not in out.getvalue()


def test_only_takes_faults_or_floods() -> None:
    with pytest.raises(ValueError, match="faults"):
        main(only="both")
