"""``cell bench faults``: for every fault, how soon it is noticed and how far the robot goes."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("faults")
def bench_faults(
    full: Annotated[
        bool, typer.Option("--full", help="60 s floods (about 55 min in all) instead of 2 s")
    ] = False,
    only: Annotated[
        str | None,
        typer.Option("--only", help="run one half: faults or floods", metavar="faults|floods"),
    ] = None,
) -> None:
    """Agents, the router and the controller killed and frozen, a partition, floods of every
    kind of message: detection time, the robot's travel after the fault, agent memory."""
    if only not in (None, "faults", "floods"):
        raise typer.BadParameter(f"takes faults or floods, not {only!r}", param_hint="--only")
    from cell.bench.faults import main

    main(full, only=only)
