"""``cell bench window``: the averaging window against the tracker's spectrum."""

from __future__ import annotations

import typer

from cell.cli import bench_app


@bench_app.command("window")
def bench_window(
    sessions: int = typer.Option(12, min=2, help="tracker sessions (seeds, each its own bias)"),
    windows: int = typer.Option(15, min=3, help="windows measured per session"),
) -> None:
    """Print σ of the window mean against the window's length, model and simulated LTD800."""
    from cell.bench.window import main

    main(sessions=sessions, windows=windows)
