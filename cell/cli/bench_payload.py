"""``cell bench payload``: payload-aware compensation (seed 004), with and without the tracker."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("payload")
def bench_payload(
    seeds: int = typer.Option(3, min=1, help="seeded KR6 cells, one after the other"),
    episodes: int = typer.Option(40, min=2, help="DDPG training episodes per cell"),
    first_seed: int = typer.Option(0, help="the first cell's seed"),
    declared_offset_kg: float = typer.Option(
        0.0, help="the task file's tool data off by this much (kg): a wrong declaration"
    ),
    save: Annotated[Path | None, typer.Option(help="folder to store the trained models in")] = None,
) -> None:
    """Print position errors (truth), corrections per adjust and training time for no
    compensation, ridge regression and DDPG, alone and as feed-forward under the tracker."""
    from cell.bench.payload import main

    main(seeds, episodes, first_seed, declared_offset_kg, save)
