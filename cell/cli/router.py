"""``cell router``: the cell's zenoh router, embedded, with the cell's keys and access control."""

from __future__ import annotations

import signal
import threading
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options
from cell.cli.options import CellFile

if TYPE_CHECKING:
    from cell.bus import BusOptions


@app.command("router")
@bus_options("router", kind="router")
def router(
    bus: BusOptions,
    cell: CellFile = None,  # whose access control the router enforces
    simulated: Annotated[
        bool,
        typer.Option("--simulated", help="a simulated cell: let the sim agents use sim/**"),
    ] = False,
    lease_s: Annotated[
        float | None, typer.Option(help="this router's lease, s (default: the config's)")
    ] = None,
) -> None:
    """Run the cell's zenoh router until Ctrl-C or SIGTERM.

    By default it listens on tls/0.0.0.0:7447 with mutual TLS (the cell's keys from `cell
    keys init`, --keys) and enforces the access control generated from the cell
    description (--cell). Plain tcp/ is accepted only on loopback, without access control.
    The same config works with the official ``zenohd -c`` (`cell keys init` writes one).
    """
    import zenoh

    from cell.bus import BusConfigError
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.deployment import router_config

    try:
        description = load_cell(cell)
        built = router_config(description, bus, lease_s=lease_s, simulated=simulated)
        session = zenoh.open(built.config)
    except (BusConfigError, CellDescriptionError) as exc:
        typer.echo(f"cell router: {exc}", err=True)
        raise typer.Exit(1) from None
    except zenoh.ZError as exc:
        typer.echo(f"cell router: cannot listen on {built.listen}: {exc}", err=True)
        raise typer.Exit(1) from None
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    typer.echo(
        f"cell router {session.zid()} listening on {', '.join(built.listen)} ({built.source})"
    )
    for note in built.notes:
        typer.echo(f"cell router: {note}")
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    typer.echo("cell router stopped")
