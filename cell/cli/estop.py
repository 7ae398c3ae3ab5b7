"""``cell estop [--clear]``: raise or clear the cell's e-stop through its PLC agent."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options

if TYPE_CHECKING:
    from cell.bus import BusOptions


@app.command("estop")
@bus_options("estop")
def estop(
    bus: BusOptions,
    clear: Annotated[bool, typer.Option("--clear", help="clear it instead of raising it")] = False,
    reason: Annotated[str, typer.Option(help="why, for the operators' log")] = "",
    cell: Annotated[
        Path | None, typer.Option(help="cell description, TOML (default: the shipped cell)")
    ] = None,
    timeout_s: Annotated[float, typer.Option(min=0.1, help="how long to wait for the PLC")] = 5.0,
) -> None:
    """Raise the e-stop (every output drops, every agent stops motion), or clear it.

    This is not a safety function: the hard e-stop belongs to the safety chain. Only the
    controller's identity may command the PLC, so over TLS it presents the controller's
    certificate from --keys.
    """
    from cell.bus import BusConfigError, deploy_config, open_session
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.clients import DeviceError, Plc
    from cell.protocol import DeviceId
    from cell.protocol.access import CONTROLLER

    try:
        description = load_cell(cell)
        with open_session(
            bus.config or deploy_config("controller"),
            cell_id=description.id,
            name="operator",
            **bus.session_args(CONTROLLER),
            options={"connect/timeout_ms": max(1, round(timeout_s * 1000))},
        ) as session:
            plc = Plc(session, DeviceId("plc", description.plc.id))
            plc.setup(timeout_s)
            state = (
                plc.clear_estop()
                if clear
                else plc.raise_estop(reason or "cell estop", source="operator")
            )
    except (CellDescriptionError, BusConfigError) as exc:
        typer.echo(f"cell estop: {exc}", err=True)
        raise typer.Exit(1) from None
    except DeviceError as exc:
        typer.echo(f"cell estop: {exc}", err=True)
        raise typer.Exit(1) from None
    if state.active:
        typer.echo(f"cell estop: e-stop ACTIVE (by {state.source}: {state.reason})")
    else:
        typer.echo("cell estop: e-stop cleared; outputs stay off until requested again")
