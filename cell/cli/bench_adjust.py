"""``cell bench adjust``: calibrate then the hexapod over seeded simulated cells, judged by the
released module; ``--agents`` the controller's own cost on the agents instead."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import bench_app
from cell.cli.bus_options import bus_options
from cell.cli.options import CellFile

if TYPE_CHECKING:
    from cell.bus import BusOptions

QUICK_RUNS = 10


@bench_app.command("adjust")
@bus_options("bench adjust")
def adjust(
    bus: BusOptions,
    runs: Annotated[
        int, typer.Option(min=1, help="seeded simulated cells (100 for the full table)")
    ] = QUICK_RUNS,
    seed: Annotated[int, typer.Option(min=0, help="seed of the first cell")] = 0,
    cell_file: CellFile = None,
    jobs: Annotated[int, typer.Option(min=1, help="seeds run in parallel processes")] = 2,
    agents: Annotated[
        bool,
        typer.Option(
            "--agents", help="the hexapod alone on agent processes: the controller's own cost"
        ),
    ] = False,
    task_file: Annotated[
        Path | None,
        typer.Option(
            "--tasks", help="the process file after calibrate (default tasks/hexapod.xml)"
        ),
    ] = None,
    dashboard: Annotated[
        bool, typer.Option(help="--agents: every seed also with the dashboard recording; the ratio")
    ] = False,
) -> None:
    """Calibrate (tasks/calibrate.xml), then reconfigure hexapod-1 (tasks/hexapod.xml) on each
    seeded cell, in this process in simulated time: p50 / p95 / max of the adjust's measured
    residual and iterations, and of the released module's measured and true error.

    --agents: the bus options reach a simulated cell already running (`cell sim`)."""
    if agents:
        from cell.bench.adjust_agents import main as agents_main

        agents_main(
            runs=runs,
            seed0=seed,
            cell_file=cell_file,
            task_file=task_file,
            bus=bus,
            dashboard=dashboard,
        )
        return
    from cell.bench.adjust import main

    main(runs=runs, seed0=seed, cell_file=cell_file, jobs=jobs, task_file=task_file)


@bench_app.command("drill")
def drill(
    runs: Annotated[
        int, typer.Option(min=1, help="seeded simulated cells (100 for the full table)")
    ] = QUICK_RUNS,
    seed: Annotated[int, typer.Option(min=0, help="seed of the first cell")] = 0,
    cell_file: CellFile = None,
    jobs: Annotated[int, typer.Option(min=1, help="seeds run in parallel processes")] = 2,
    task_file: Annotated[
        Path | None,
        typer.Option("--tasks", help="the process file after calibrate (default tasks/drill.xml)"),
    ] = None,
) -> None:
    """Calibrate (tasks/calibrate.xml), then drill frame-1's holes (tasks/drill.xml) on each
    seeded cell, in this process in simulated time: p50 / p95 / max of each hole's true and
    measured position error, the drill loop's residual and iterations."""
    from cell.bench.drill import main

    main(runs=runs, seed0=seed, cell_file=cell_file, jobs=jobs, task_file=task_file)
