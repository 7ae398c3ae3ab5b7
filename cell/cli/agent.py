"""``cell agent <kind>``: one device agent (tracker, robot, plc, module) as its own process."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli import app
from cell.cli.options import CellFile


@app.command("agent")
def agent(
    kind: Annotated[str, typer.Argument(help="tracker, robot, plc or module")],
    id: Annotated[
        str | None, typer.Option("--id", help="device id (default: the cell description's)")
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option(help="router endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable)"),
    ] = None,
    listen: Annotated[
        list[str] | None, typer.Option(help="endpoint to listen on instead (repeatable)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="zenoh JSON5 config (default: deploy/<kind>.json5)")
    ] = None,
    cell: CellFile = None,
    seed: Annotated[int | None, typer.Option(min=0, help="seed of the simulated cell")] = None,
    driver: Annotated[str, typer.Option(help="device driver: sim")] = "sim",
) -> None:
    """Run one device agent until Ctrl-C or SIGTERM."""
    from cell.bus import BusConfigError
    from cell.celldesc import CellDescriptionError
    from devices.process import load_cell_file, run_agent

    try:
        description = load_cell_file(cell)
        status = run_agent(
            kind,
            cell=description,
            device_id=id,
            config_file=config,
            connect=connect,
            listen=listen,
            seed=seed,
            driver=driver,
            say=typer.echo,
        )
    except (CellDescriptionError, ValueError, KeyError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) else exc
        typer.echo(f"cell agent {kind}: {message}", err=True)
        raise typer.Exit(2) from None
    except BusConfigError as exc:
        typer.echo(f"cell agent {kind}: {exc}", err=True)
        raise typer.Exit(1) from None
    raise typer.Exit(status)
