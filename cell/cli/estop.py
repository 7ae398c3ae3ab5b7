"""``cell estop [--reset]``: raise the cell's e-stop through its PLC agent, or reset it there."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import PanelOption, bus_options
from cell.cli.options import CellFile

if TYPE_CHECKING:
    from cell.bus import BusOptions


@app.command("estop")
@bus_options("estop")
def estop(
    bus: BusOptions,
    reset: Annotated[
        bool,
        typer.Option(
            "--reset",
            help="reset it instead, at the PLC's local panel: only on the PLC agent's host, "
            "as its user or root",
        ),
    ] = False,
    clear: Annotated[bool, typer.Option("--clear", hidden=True)] = False,
    reason: Annotated[str, typer.Option(help="why, for the operators' log")] = "",
    panel: PanelOption = None,
    cell: CellFile = None,
    timeout_s: Annotated[float, typer.Option(min=0.1, help="how long to wait for the PLC")] = 5.0,
) -> None:
    """Raise the e-stop (every output drops, every agent stops motion), or reset it.

    Anyone allowed on the bus may raise the e-stop; nobody on the bus may clear it. It is
    reset only by a deliberate local action at the PLC (ISO 13850): ``cell estop --reset``
    on the PLC agent's host. A reset energises nothing: outputs and motions must be
    commanded again. This is not a safety function: the hard e-stop belongs to the safety
    chain. Only the controller's identity may command the PLC, so over TLS raising presents
    the controller's certificate from --keys.
    """
    from cell.bus import BusConfigError, deploy_config, open_session
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.clients import DeviceError, Plc
    from cell.protocol import DeviceId
    from cell.protocol.access import CONTROLLER
    from cell.safety.panel import PanelError, default_panel_path, request_reset

    if clear:
        typer.echo(
            "cell estop: --clear is gone: the e-stop is reset only at the PLC; run "
            "`cell estop --reset` on the PLC agent's host",
            err=True,
        )
        raise typer.Exit(2)
    try:
        description = load_cell(cell)
    except CellDescriptionError as exc:
        typer.echo(f"cell estop: {exc}", err=True)
        raise typer.Exit(1) from None
    if reset:
        where = panel or default_panel_path(description.id, description.plc.id)
        try:
            answer = request_reset(where, reason or "operator", timeout_s)
        except PanelError as exc:
            typer.echo(f"cell estop: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(f"cell estop: {answer}")
        return
    try:
        with open_session(
            bus.config or deploy_config("controller"),
            cell_id=description.id,
            name="operator",
            **bus.session_args(CONTROLLER),
            options={"connect/timeout_ms": max(1, round(timeout_s * 1000))},
        ) as session:
            plc = Plc(session, DeviceId("plc", description.plc.id))
            plc.setup(timeout_s)
            state = plc.raise_estop(reason or "cell estop", source="operator")
    except (BusConfigError, DeviceError) as exc:
        typer.echo(f"cell estop: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"cell estop: e-stop ACTIVE (by {state.source}: {state.reason})")
