"""``cell dashboard``: the operator dashboard in Rerun, a subscriber on the cell's bus."""

from __future__ import annotations

import os
import re
import signal
import socket
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options

if TYPE_CHECKING:
    from cell.bus import BusOptions

RERUN = "Rerun viewer (several at once are fine)"


def _default_name() -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", f"{socket.gethostname()}-{os.getpid()}")


def _watch_parent(pid: int, stop: threading.Event) -> None:
    """Set ``stop`` when process ``pid`` has gone (the controller that started a recorder)."""
    while not stop.wait(0.5):
        if os.getppid() != pid:
            stop.set()


@app.command("dashboard")
@bus_options("dashboard")
def dashboard(
    bus: BusOptions,
    cell_file: Annotated[
        Path | None,
        typer.Option("--cell", help="cell description TOML (default: the default cell)"),
    ] = None,
    cell_id: Annotated[
        str | None, typer.Option(help="cell id of the bus keys (default: the description's)")
    ] = None,
    save: Annotated[
        Path | None, typer.Option(help="save the recording to this .rrd", rich_help_panel=RERUN)
    ] = None,
    serve: Annotated[
        bool,
        typer.Option(
            help="serve the web viewer (the default when no other sink is given)",
            rich_help_panel=RERUN,
        ),
    ] = False,
    spawn: Annotated[
        bool, typer.Option(help="start the native viewer (needs a display)", rich_help_panel=RERUN)
    ] = False,
    viewer: Annotated[
        str | None,
        typer.Option(
            help="stream to a running viewer at this gRPC URL "
            "(Rerun's --connect/--url), e.g. rerun+http://127.0.0.1:9876/proxy",
            rich_help_panel=RERUN,
        ),
    ] = None,
    bind: Annotated[
        str, typer.Option(help="address the served viewer listens on", rich_help_panel=RERUN)
    ] = "127.0.0.1",
    grpc_port: Annotated[
        int, typer.Option(help="port of the served gRPC recording", rich_help_panel=RERUN)
    ] = 9876,
    web_port: Annotated[
        int, typer.Option(help="port of the served web viewer", rich_help_panel=RERUN)
    ] = 9090,
    rate: Annotated[
        float, typer.Option(min=0.5, max=200.0, help="frames per second of the 3D scene")
    ] = 20.0,
    sim_truth: Annotated[
        bool, typer.Option(help="show the simulation's true poses under /world/sim_truth")
    ] = True,
    run_id: Annotated[
        str | None, typer.Option(help="recording id and name (a recorder of one run)")
    ] = None,
    name: Annotated[
        str | None, typer.Option(help="this dashboard's name on the bus (liveliness token)")
    ] = None,
    linger: Annotated[
        float, typer.Option(min=0.0, help="s to wait for a run's last events when stopped")
    ] = 2.0,
    parent_pid: Annotated[int | None, typer.Option(hidden=True)] = None,
) -> None:
    """Show the cell live in Rerun: the 3D scene, convergence plots and the task log.

    It only listens: events of the controller, states of the devices, the
    e-stop and liveliness. Run it on any host that reaches the cell's router.
    The bus is --connect (as for every cell command); Rerun's sinks are
    --save, --serve, --spawn and --viewer (Rerun's own --connect/--url).
    Stop with Ctrl-C: the recording is flushed and closed.
    """
    from cell.bus import BusConfigError, deploy_config, open_session
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.dashboard.app import Dashboard, run_dashboard
    from cell.dashboard.blueprint import default_blueprint
    from cell.dashboard.layout import CellLayout
    from cell.dashboard.recorder import READY
    from cell.dashboard.sinks import SinkError, Sinks, close_recording, open_recording
    from cell.protocol.access import DASHBOARD

    try:
        cell = load_cell(cell_file)
    except CellDescriptionError as exc:
        typer.echo(f"cell dashboard: {exc}", err=True)
        raise typer.Exit(2) from None
    sinks = Sinks(
        save=save,
        serve=serve or not (save or spawn or viewer),
        spawn=spawn,
        viewer=viewer,
        bind=bind,
        grpc_port=grpc_port,
        web_port=web_port,
    )
    try:
        sinks.check()
    except SinkError as exc:
        typer.echo(f"cell dashboard: {exc}", err=True)
        raise typer.Exit(2) from None
    layout = CellLayout.from_description(cell)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    if parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(parent_pid, stop), daemon=True).start()
    me = name or _default_name()
    try:
        with open_session(
            bus.config if bus.config is not None else deploy_config("dashboard"),
            cell_id=cell_id or cell.id,
            name=f"dashboard/{me}",
            **bus.session_args(DASHBOARD),
        ) as session:
            rec, where = open_recording(
                sinks, default_blueprint(layout), recording_id=run_id, recording_name=run_id
            )
            try:
                for line in where:
                    typer.echo(f"cell dashboard: {line}")
                dash = Dashboard(rec, layout, sim_truth=sim_truth)
                stats = run_dashboard(
                    session,
                    dash,
                    stop,
                    name=me,
                    rate_hz=rate,
                    linger_s=linger,
                    on_ready=lambda key: typer.echo(f"{READY}, liveliness token {key}"),
                )
            finally:
                close_recording(rec)
    except (BusConfigError, SinkError, ValueError) as exc:
        typer.echo(f"cell dashboard: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(
        f"cell dashboard: stopped after {stats.events} events and {stats.states} states"
        + (f", {stats.decode_errors} unreadable" if stats.decode_errors else "")
        + (f", {stats.dropped} dropped" if stats.dropped else "")
    )
