"""``cell bench ballbar``, ``drill-grid`` and ``realtime``: the real-time loop, measured."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app
from cell.cli.options import BathCellFile


@bench_app.command("ballbar")
def ballbar(
    feed: Annotated[
        list[float] | None, typer.Option(help="feed, mm/min (repeatable; default 250, 500, 1000)")
    ] = None,
    mode: Annotated[
        list[str] | None,
        typer.Option(help="none, position, path, path+asc, path+ff (repeatable; default all)"),
    ] = None,
    circles: Annotated[
        int, typer.Option(min=1, max=4, help="circles each way (the seed ran 2)")
    ] = 1,
    seed: Annotated[int | None, typer.Option(help="seed of the simulated cell")] = None,
    cell_file: BathCellFile = None,
    jobs: Annotated[
        int, typer.Option(min=1, max=8, help="feeds run at once, one process each")
    ] = 1,
) -> None:
    """The Bath seed's ballbar test on the simulated Bath cell, in simulated time: RMS, p95,
    radius error, the largest reversal spike and the cycle time per feed and loop mode."""
    from cell.bench.ballbar import FEEDS_MM_MIN, MODES, main

    modes = mode or list(MODES)
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        raise typer.BadParameter(f"unknown mode {', '.join(unknown)} (modes: {', '.join(MODES)})")
    main(
        cell_file=cell_file,
        feeds=feed or list(FEEDS_MM_MIN),
        modes=modes,
        circles=circles,
        seed=seed,
        jobs=jobs,
    )


@bench_app.command("realtime")
def realtime(
    duration: Annotated[float, typer.Option(min=5.0, help="seconds of path under the loop")] = 60.0,
    feed: Annotated[float, typer.Option(min=1.0, help="feed, mm/min")] = 1000.0,
    cell_file: BathCellFile = None,
) -> None:
    """The loop's timing in the robot agent's process, wall clock: cycle period, compute time,
    late cycles and the latency from a tracker sample to its correction."""
    from cell.bench.realtime_timing import main

    main(duration_s=duration, feed_mm_min=feed, cell_file=cell_file)


@bench_app.command("drill-grid")
def drill_grid(
    mode: Annotated[
        list[str] | None, typer.Option(help="none, 3dof, 6dof (repeatable; default all)")
    ] = None,
    blocks: Annotated[int, typer.Option(min=1, max=4, help="block positions (the seed's 4)")] = 4,
    jobs: Annotated[
        int, typer.Option(min=1, max=3, help="modes run at once, one process each")
    ] = 1,
    cell_file: BathCellFile = None,
) -> None:
    """The Bath seed's block drilling, 5×5 holes per block, with and without the loop, in
    simulated time: hole position error p50 / p95 / max and normality."""
    from cell.bench.drill_grid import MODES, main

    modes = mode or list(MODES)
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        raise typer.BadParameter(f"unknown mode {', '.join(unknown)} (modes: {', '.join(MODES)})")
    main(cell_file=cell_file, modes=modes, blocks=blocks, jobs=jobs)
