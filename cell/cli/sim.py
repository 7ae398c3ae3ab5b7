"""``cell sim``: the simulated cell (a router and every agent as processes) until Ctrl-C."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options
from cell.cli.options import CellFile

if TYPE_CHECKING:
    from cell.bus import BusOptions


@app.command("sim")
@bus_options("sim", kind="launcher")
def sim(
    bus: BusOptions,
    cell: CellFile = None,
    seed: Annotated[int | None, typer.Option(min=0, help="seed of the simulated cell")] = None,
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
    ``cell agent ...`` processes started elsewhere. The router listens on
    tcp/127.0.0.1:7447 (--listen), on loopback only and without TLS or access control;
    with --keys (from `cell keys init`) it may listen on tls/<address>:<port>, with
    mutual TLS and the cell's access control.
    """
    from cell.celldesc import CellDescriptionError, cell_devices, load_cell
    from cell.launcher import SIM_ENDPOINT, SimCell, SimCellError
    from cell.safety.panel import default_panel_path

    try:
        description = load_cell(cell)
    except CellDescriptionError as exc:
        typer.echo(f"cell sim: {exc}", err=True)
        raise typer.Exit(2) from None
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        if len(bus.listen) > 1:
            raise SimCellError("the simulated cell's router listens on one endpoint")
        listen = bus.listen[0] if bus.listen else SIM_ENDPOINT
        simcell = SimCell(
            description,
            seed=seed,
            listen=listen,
            runs_dir=logs,
            quiet=not verbose,
            keys=bus.keys,
            panel=default_panel_path(description.id, description.plc.id),
        )
        with simcell as cell_:
            devices = ", ".join(str(d) for d in cell_devices(cell_.cell))
            typer.echo(
                f"cell sim: cell {cell_.cell.id!r} (seed {cell_.cell.sim.seed}) at "
                f"{cell_.endpoint}: {devices} alive after {cell_.startup_s:.1f} s; Ctrl-C stops"
            )
            typer.echo(f"cell sim: {cell_.transport}")
            typer.echo(
                "cell sim: the e-stop was reset at the PLC's panel at start; after an e-stop, "
                "reset it with `cell estop --reset`"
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
