"""``cell validate``: read and check a task file before anything moves."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cell.cli import app
from cell.cli.options import CellFile
from cell.store import DATABASE_NAME, DEFAULT_RUNS_DIR


@app.command("validate")
def validate_command(
    file: Annotated[Path, typer.Argument(help="task file exported from CAD (XML)")],
    cell_file: CellFile = None,
    runs_dir: Annotated[
        Path,
        typer.Option(help="runs folder whose store holds the latest calibrations and locations"),
    ] = DEFAULT_RUNS_DIR,
) -> None:
    """Check a task file: schema, units, names, module states and reach.

    Exit 0 when it can run (with a summary), 2 when it cannot (every problem as
    file:line: ...), 1 when the cell description or the store cannot be read.
    """
    from cell import taskxml
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.reachability import default_inverse_kinematics
    from cell.store import Store, StoreError
    from cell.tasks import Environment

    try:
        cell = load_cell(cell_file)
        store = Store.open(runs_dir, create=False) if (runs_dir / DATABASE_NAME).exists() else None
    except (CellDescriptionError, StoreError) as exc:
        print(f"cell validate: {exc}", file=sys.stderr)
        raise typer.Exit(1) from exc
    try:
        environment = Environment.for_cell(cell, store, default_inverse_kinematics(cell))
    finally:
        if store is not None:
            store.close()
    result = taskxml.validate(file, environment=environment)
    for problem in result.problems:
        print(problem, file=sys.stderr)
    if result.sequence is None:
        count = len(result.errors)
        print(f"{file}: {count} error{'s' * (count != 1)}; nothing was run", file=sys.stderr)
        raise typer.Exit(2)
    sequence = result.sequence
    name = f' "{sequence.name}"' if sequence.name else ""
    print(
        f"{file}: valid{name}, {len(sequence.tasks)} tasks, lengths in "
        f"{sequence.length_unit}, angles in {sequence.angle_unit}, cell {cell.id!r}"
    )
    width = max((len(t.type_name()) for t in sequence.tasks), default=4)
    ids = max((len(t.id or "") for t in sequence.tasks), default=2)
    for index, task in enumerate(sequence.tasks, start=1):
        print(
            f"  {index:>3}  line {task.sourceline:<4} {task.type_name():<{width}}  "
            f"{task.id or '':<{ids}}  {task.summary()}"
        )
