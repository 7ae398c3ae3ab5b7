"""``cell execute``: run a task file from CAD on the cell, closed through the tracker."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.cli.bus_options import bus_options
from cell.cli.options import CellFile, rerun_options
from cell.dashboard.sinks import Sinks
from cell.store import DEFAULT_RUNS_DIR

if TYPE_CHECKING:
    from cell.bus import BusOptions

HELP = (
    "Run a task file: probe, dock, adjust, drill, each precise motion closed through the "
    "tracker; journal every step and write runs/<run>/report.json.\n\n"
    "Without --connect it uses the agents at the router of deploy/controller.json5 (over "
    "mutual TLS with the cell's keys, --keys) or of a `cell sim` on this host, and if none "
    "answer (and neither --no-sim nor --keys is given) starts the simulated cell itself, on "
    "loopback without TLS. Exit 0 when "
    "the run completed, 1 when it failed or was aborted, 2 when an input is invalid "
    "(nothing moved; every problem as file:line: ...), which includes a task that would "
    "use a relation no calibration measured (unless --allow-nominal)."
)


@app.command("execute", help=HELP)
@rerun_options(
    save_help="save the recording here instead of runs/<run>/recording.rrd",
    serve_help="serve the web viewer live; its URL is printed, and it keeps serving the "
    "run's recording after the run until Ctrl-C",
)
@bus_options("execute")
def execute_command(
    bus: BusOptions,
    rerun: Sinks,
    file: Annotated[Path, typer.Argument(help="task file exported from CAD (XML)")],
    cell_file: CellFile = None,
    no_sim: Annotated[
        bool,
        typer.Option("--no-sim", help="never start the simulated cell; fail if no agents answer"),
    ] = False,
    yes: Annotated[
        bool, typer.Option("--yes", "-y", help="acknowledge every operator message automatically")
    ] = False,
    resume: Annotated[
        str | None,
        typer.Option(metavar="RUN", help="continue a run at its first unfinished task"),
    ] = None,
    report: Annotated[
        Path | None, typer.Option(metavar="PATH", help="also write the report here")
    ] = None,
    runs_dir: Annotated[
        Path, typer.Option(help="runs folder: the store and one folder per run")
    ] = DEFAULT_RUNS_DIR,
    seed: Annotated[
        int | None, typer.Option(min=0, help="seed of a simulated cell started here")
    ] = None,
    no_recording: Annotated[
        bool, typer.Option("--no-recording", help="do not record runs/<run>/recording.rrd")
    ] = False,
    payload_model: Annotated[
        Path | None,
        typer.Option(
            metavar="PATH",
            help="a trained payload-aware model (docs/payload.md): feed-forward of every "
            "compensated approach, refused outside the payloads and region it was trained for",
        ),
    ] = None,
    allow_nominal: Annotated[
        bool,
        typer.Option(
            "--allow-nominal",
            help="run even where a relation a calibration measures is only nominal (the "
            "report and the summary list each); without it such a run is refused",
        ),
    ] = False,
) -> None:
    """``cell execute``: see `HELP` and docs/controller.md."""
    from cell.controller.session import ExecuteOptions, execute

    status = execute(
        ExecuteOptions(
            file=file,
            cell_file=cell_file,
            bus=bus,
            no_sim=no_sim,
            yes=yes,
            resume=resume,
            report=report,
            runs_dir=runs_dir,
            seed=seed,
            sinks=rerun,
            no_recording=no_recording,
            payload_model=payload_model,
            allow_nominal=allow_nominal,
        )
    )
    raise typer.Exit(status)
