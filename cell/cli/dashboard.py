"""``cell dashboard``: the operator dashboard in Rerun, a subscriber on the cell's bus."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import socket
import threading
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options
from cell.cli.options import CellFile, rerun_options
from cell.dashboard.sinks import Sinks

if TYPE_CHECKING:
    from cell.bus import BusOptions


def _default_name() -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", f"{socket.gethostname()}-{os.getpid()}")


def _watch_parent(pid: int, stop: threading.Event) -> None:
    """Set ``stop`` when process ``pid`` has gone (the controller that started a recorder)."""
    while not stop.wait(0.5):
        if os.getppid() != pid:
            stop.set()


@app.command("dashboard")
@rerun_options(
    save_help="save the recording to this .rrd",
    serve_help="serve the web viewer; the default when no other sink is given",
)
@bus_options("dashboard")
def dashboard(
    bus: BusOptions,
    rerun: Sinks,
    cell_file: CellFile = None,
    cell_id: Annotated[
        str | None, typer.Option(help="cell id of the bus keys (default: the description's)")
    ] = None,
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
    --save, --serve, --spawn and --url, as for every command that records.
    Stop with Ctrl-C: the recording is flushed and closed.
    """
    from cell.bus import BusConfigError, deploy_config, open_session
    from cell.celldesc import CellDescriptionError, load_cell
    from cell.dashboard.app import Dashboard, run_dashboard
    from cell.dashboard.blueprint import default_blueprint
    from cell.dashboard.layout import CellLayout
    from cell.dashboard.recorder import READY
    from cell.dashboard.sinks import SinkError, close_recording, open_recording
    from cell.protocol.access import DASHBOARD

    try:
        cell = load_cell(cell_file)
    except CellDescriptionError as exc:
        typer.echo(f"cell dashboard: {exc}", err=True)
        raise typer.Exit(2) from None
    sinks = rerun if rerun.any else dataclasses.replace(rerun, serve=True)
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
