"""``cell bench adjust``: the hexapod adjustment over seeded simulated cells, as a table."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import bench_app
from cell.cli.bus_options import bus_options

if TYPE_CHECKING:
    from cell.bus import BusOptions


@bench_app.command("adjust")
@bus_options("bench adjust")
def adjust(
    bus: BusOptions,
    runs: Annotated[int, typer.Option(min=1, help="seeded simulated cells to run")] = 100,
    seed: Annotated[int, typer.Option(min=0, help="seed of the first cell")] = 0,
    cell_file: Annotated[
        Path | None, typer.Option("--cell", help="cell description (TOML)")
    ] = None,
    task_file: Annotated[
        Path | None, typer.Option("--tasks", help="task file (default tasks/hexapod.xml)")
    ] = None,
    dashboard: Annotated[
        bool, typer.Option(help="run every seed also with the dashboard recording; the ratio")
    ] = False,
) -> None:
    """Iterations, wall time, measured and true residual and the controller's own time per
    iteration of the hexapod adjustment (thesis 8.2), as p50 / p95 / max.

    --connect reaches a simulated cell already running there (`cell sim`)."""
    from cell.bench.adjust import main

    main(
        runs=runs,
        seed0=seed,
        cell_file=cell_file,
        task_file=task_file,
        bus=bus,
        dashboard=dashboard,
    )
