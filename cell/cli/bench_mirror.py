"""``cell bench mirror``: seed 002's off-line mirror correction over seeded parts."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("mirror")
def bench_mirror(
    parts: Annotated[int, typer.Option(min=2, help="seeded parts (each machined six times)")] = 10,
    cell_file: Annotated[
        Path | None,
        typer.Option("--cell", help="machining cell description; default: the built-in one"),
    ] = None,
) -> None:
    """Machine each part raw, mirrored naively, with the seed's zones, twice, with the
    response identified and with the previous part's: print the true figures."""
    from cell.bench.mirror import main

    main(parts=parts, cell_file=cell_file)
