"""``cell bench bus``: encodings, latency, throughput and sustained rates on the bus."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("bus")
def bench_bus(
    section: Annotated[
        list[str] | None,
        typer.Option(help="encoding, latency, throughput or sustained (repeatable; default: all)"),
    ] = None,
    latency_messages: Annotated[int, typer.Option(min=10, help="messages per latency path")] = 5000,
    rate_hz: Annotated[
        float, typer.Option(min=1.0, help="latency publishing rate per path")
    ] = 500.0,
    throughput_messages: Annotated[int, typer.Option(min=100)] = 50_000,
    duration_s: Annotated[float, typer.Option(min=1.0, help="sustained test length, s")] = 60.0,
    router: Annotated[
        bool, typer.Option("--router/--peer", help="through a router process, or peer to peer")
    ] = True,
    agents: Annotated[
        bool,
        typer.Option(help="sustained: the real agents' streams of a simulated cell (cell sim)"),
    ] = False,
) -> None:
    """Typed cell messages beside raw zenoh bytes, in the same run; exits 1 if data was lost."""
    from cell.bench.bus import SECTIONS, main

    chosen = section or list(SECTIONS)
    try:
        ok = main(
            chosen,
            latency_messages,
            rate_hz,
            throughput_messages,
            duration_s,
            router,
            agents=agents,
        )
    except ValueError as exc:
        typer.echo(f"cell bench bus: {exc}", err=True)
        raise typer.Exit(2) from None
    if not ok:
        raise typer.Exit(1)
