"""``cell bench sim`` and ``cell bench fidelity``: the simulated cell's cost and its fidelity."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("sim")
def sim(
    ticks: Annotated[int, typer.Option(min=10, help="4 ms steps to time per scenario")] = 2000,
    seed: Annotated[int, typer.Option(help="seed of the simulated robot")] = 0,
) -> None:
    """µs per 4 ms step of the simulated robot, at rest and in motion."""
    from cell.bench.sim import main

    main(ticks=ticks, seed=seed)


@bench_app.command("fidelity")
def fidelity(
    seed: Annotated[int, typer.Option(help="seed of the simulated devices")] = 0,
    markdown: Annotated[
        bool, typer.Option(help="print the table of docs/simulation-fidelity.md")
    ] = False,
    device: Annotated[
        list[str] | None,
        typer.Option(help="only this device's rows, e.g. robot (repeatable; default: all)"),
    ] = None,
) -> None:
    """Run the source documents' experiments on the simulation; each figure beside the source's.

    Exits with 1 if any figure is out of its tolerance.
    """
    from rich.console import Console
    from rich.table import Table

    from cell.bench.fidelity.table import PRODUCERS, markdown_table

    device = device or []
    unknown = sorted(set(device) - set(PRODUCERS))
    if unknown:
        known = ", ".join(sorted(PRODUCERS))
        raise typer.BadParameter(f"no fidelity rows for {', '.join(unknown)} (known: {known})")
    rows = [
        row
        for name, produce in PRODUCERS.items()
        if not device or name in device
        for row in produce(seed)
    ]
    if markdown:
        typer.echo(markdown_table(rows))
    else:
        table = Table(title=f"Simulation fidelity (seed {seed})")
        for column in ("experiment", "seed's figure", "tolerance", "measured", ""):
            table.add_column(column)
        for row in rows:
            verdict = "[green]ok[/green]" if row.passed else "[red]out[/red]"
            table.add_row(
                row.experiment, row.seed_text(), row.tolerance, row.measured_text(), verdict
            )
        Console().print(table)
    if not all(row.passed for row in rows):
        raise typer.Exit(1)
