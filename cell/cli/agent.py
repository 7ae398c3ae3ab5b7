"""``cell agent <kind>``: one device agent (tracker, robot, plc, module) as its own process."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import PanelOption, bus_options
from cell.cli.options import CellFile

if TYPE_CHECKING:
    from cell.bus import BusOptions


@app.command("agent")
@bus_options("agent", kind="agent")
def agent(
    bus: BusOptions,
    kind: Annotated[
        str | None, typer.Argument(help="tracker, robot, plc or module", show_default=False)
    ] = None,
    id: Annotated[
        str | None, typer.Option("--id", help="device id (default: the cell description's)")
    ] = None,
    cell: CellFile = None,
    seed: Annotated[int | None, typer.Option(min=0, help="seed of the simulated cell")] = None,
    driver: Annotated[
        str, typer.Option(help="device driver, e.g. sim, rsi, egm (see --list-drivers)")
    ] = "sim",
    driver_config: Annotated[
        Path | None, typer.Option(help="the driver's configuration file (rsi, egm: TOML)")
    ] = None,
    list_drivers: Annotated[
        bool, typer.Option("--list-drivers", help="list the installed drivers and exit")
    ] = False,
    panel: PanelOption = None,
) -> None:
    """Run one device agent until Ctrl-C or SIGTERM.

    On the plant: ``cell agent robot --connect tls/<router>:7447 --keys /etc/cell/keys``;
    it presents the certificate of its identity (robot-r1). Plain tcp/ only on loopback.
    """
    from cell.bus import BusConfigError
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.safety.panel import PanelError
    from devices.agent import AgentError
    from devices.process import run_agent

    if list_drivers:
        _list_drivers(kind)
        return
    if kind is None:
        typer.echo("cell agent: name the agent's kind: tracker, robot, plc or module", err=True)
        raise typer.Exit(2)
    try:
        description = load_cell(cell)
        status = run_agent(
            kind,
            cell=description,
            device_id=id,
            bus=bus,
            seed=seed,
            driver=driver,
            driver_config=driver_config,
            panel=panel,
            say=typer.echo,
        )
    except (CellDescriptionError, ValueError, KeyError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) else exc
        typer.echo(f"cell agent {kind}: {message}", err=True)
        raise typer.Exit(2) from None
    except (BusConfigError, AgentError, PanelError) as exc:
        typer.echo(f"cell agent {kind}: {exc}", err=True)
        raise typer.Exit(1) from None
    raise typer.Exit(status)


def _list_drivers(kind: str | None) -> None:
    """One line per installed driver: kind, name, what it is, what --driver-config it needs."""
    from devices.drivers import DriverRegistry

    registry = DriverRegistry.default()
    for driver in sorted(registry, key=lambda d: (d.kind, d.name)):
        if kind is not None and driver.kind != kind:
            continue
        config = f" (--driver-config: {driver.config})" if driver.config else ""
        origin = "" if driver.origin == "core" else f" [{driver.origin}]"
        typer.echo(f"{driver.kind:8} {driver.name:6} {driver.summary}{config}{origin}")
    for problem in registry.broken:
        typer.echo(f"broken: {problem}", err=True)
