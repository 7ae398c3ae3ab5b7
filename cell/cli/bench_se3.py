"""``cell bench se3``: what the hot-path rotation conversions cost against scipy."""

from __future__ import annotations

import typer

from cell.cli import bench_app


@bench_app.command("se3")
def bench_se3(
    calls: int = typer.Option(5000, min=10, help="calls timed per row and per implementation"),
) -> None:
    """Print the cost of cell.se3's conversions and of scipy's Rotation for the same inputs."""
    from cell.bench.se3 import main

    main(calls=calls)
