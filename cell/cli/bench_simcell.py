"""``cell bench simcell``: start, reset and fault detection times of the simulated cell."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("simcell")
def bench_simcell(
    starts: Annotated[int, typer.Option(min=1, help="cells started one after the other")] = 3,
    resets: Annotated[int, typer.Option(min=1, help="resets to a new seed in one cell")] = 5,
) -> None:
    """Seconds from launch to every agent alive, per reset, and to a faulty agent reported."""
    from cell.bench.simcell import main

    main(starts, resets)
