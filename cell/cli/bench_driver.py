"""``cell bench driver``: a robot protocol driver's answer times, late answers and latency."""

from __future__ import annotations

from typing import Annotated

import typer

from cell.cli import bench_app


@bench_app.command("driver")
def driver(
    protocol: Annotated[str, typer.Option(help="rsi (KUKA) or egm (ABB)")] = "rsi",
    duration: Annotated[float, typer.Option(min=2.0, help="seconds of 4 ms cycles")] = 60.0,
    priority: Annotated[
        int,
        typer.Option(
            min=0, max=99, help="SCHED_FIFO priority of the driver and the robot side (0: none)"
        ),
    ] = 20,
) -> None:
    """Answer time p50/p99/p99.9/max, late and missing answers, bus command → correction."""
    if protocol not in ("rsi", "egm"):
        raise typer.BadParameter(f"--protocol must be rsi or egm, got {protocol!r}")
    from cell.bench.driver import main

    main(protocol, duration, priority)
