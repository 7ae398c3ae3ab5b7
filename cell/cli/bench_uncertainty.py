"""``cell bench uncertainty``: U(P) at every compensated task's planned pose."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("uncertainty")
def bench_uncertainty(
    files: Annotated[
        list[Path] | None, typer.Argument(help="task files (default: the shipped ones)")
    ] = None,
    cell_file: Annotated[
        Path | None, typer.Option("--cell", help="cell description (TOML)")
    ] = None,
) -> None:
    """Print U(P) and its repeatability beside each compensated task's tolerance."""
    from cell.bench.uncertainty import main

    main(files=files, cell_file=cell_file)
