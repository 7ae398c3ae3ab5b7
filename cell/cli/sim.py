"""``cell sim``: the simulated cell (a router and every agent as processes) until Ctrl-C."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Annotated

import typer

from cell.cli import app
from cell.cli.options import CellFile


@app.command("sim")
def sim(
    cell: CellFile = None,
    seed: Annotated[int | None, typer.Option(min=0, help="seed of the simulated cell")] = None,
    listen: Annotated[str, typer.Option(help="the router's endpoint")] = "tcp/127.0.0.1:7447",
    logs: Annotated[
        Path | None,
        typer.Option(help="each process's log under this directory (default: a temporary one)"),
    ] = None,
    verbose: Annotated[
        bool, typer.Option("--verbose", help="the processes' output on this terminal instead")
    ] = False,
) -> None:
    """Run the simulated cell in the foreground; Ctrl-C stops every process cleanly.

    ``cell execute`` in another terminal finds its agents at the router; so do
    ``cell agent ...`` processes started elsewhere.
    """
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.launcher import SimCell, SimCellError, cell_devices

    try:
        description = load_cell(cell)
    except CellDescriptionError as exc:
        typer.echo(f"cell sim: {exc}", err=True)
        raise typer.Exit(2) from None
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        with SimCell(
            description, seed=seed, listen=listen, runs_dir=logs, quiet=not verbose
        ) as cell_:
            devices = ", ".join(str(d) for d in cell_devices(cell_.cell))
            typer.echo(
                f"cell sim: cell {cell_.cell.id!r} (seed {cell_.cell.sim.seed}) at "
                f"{cell_.endpoint}: {devices} alive after {cell_.startup_s:.1f} s; Ctrl-C stops"
            )
            if not verbose:
                typer.echo(f"cell sim: logs in {cell_.directory}")
            while not stop.wait(0.5):
                for name, process in cell_.processes.items():
                    if process.poll() is not None:
                        log = cell_.logs.get(name)
                        typer.echo(
                            f"cell sim: {name} exited with status {process.returncode}"
                            + (f"; see {log}" if log else ""),
                            err=True,
                        )
                        stop.set()
    except SimCellError as exc:
        typer.echo(f"cell sim: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo("cell sim: stopped")
