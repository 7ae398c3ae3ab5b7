"""``cell bench clamp``: clamping a locked module, stiff and under soft servo."""

from __future__ import annotations

import typer

from cell.cli import bench_app


@bench_app.command("clamp")
def bench_clamp(
    seeds: int = typer.Option(10, min=1, help="seeded simulated cells"),
    seed: int = typer.Option(0, min=0, help="the first seed"),
) -> None:
    """Print how far the chuck pushes a locked hexapod when it clamps off its Capto."""
    from cell.bench.clamp import main

    main(seeds=seeds, seed0=seed)
