"""How long the simulated cell takes to start and reset, and to notice a faulty agent.

``cell bench simcell`` starts `cell.launcher.SimCell` (a router and every agent as
processes, from the deploy configs) several times and times each start until every agent
holds its liveliness token, then in one cell: ``reset`` to a new seed until every agent
has answered and until the tracker measures again, and how long the controller side
(`cell.clients.CellClients`) takes to report a SIGKILLed tracker and a SIGSTOPped robot.
"""

from __future__ import annotations

import signal
import statistics
import threading
import time
from dataclasses import dataclass

from rich.console import Console
from rich.table import Table

from cell.bus import deploy_config, open_session
from cell.clients import CellClients, DeviceError, DeviceLost, DeviceStalled
from cell.launcher import SimCell

__all__ = ["Timing", "main"]


@dataclass(frozen=True)
class Timing:
    what: str
    seconds: list[float]
    note: str = ""


def measure_startup(runs: int) -> Timing:
    times = []
    for seed in range(runs):
        with SimCell(seed=seed) as cell:
            assert cell.startup_s is not None
            times.append(cell.startup_s)
    return Timing("start: launch to every agent alive", times, "router + 5 agent processes")


def measure_in_one_cell(resets: int) -> list[Timing]:
    rows = []
    with SimCell(seed=100) as cell, open_session(
        deploy_config("controller"), cell_id=cell.cell.id, name="bench", connect=[cell.endpoint]
    ) as bus:  # fmt: skip
        started = time.monotonic()
        clients = CellClients.connect(bus, cell.cell, timeout_s=30.0)
        rows.append(Timing("connect: CellClients.connect", [time.monotonic() - started]))
        assert clients.sim is not None
        replies, measuring = [], []
        for seed in range(101, 101 + resets):
            started = time.monotonic()
            clients.sim.reset(seed)
            replies.append(time.monotonic() - started)
            clients.tracker.wait_ok(15.0)
            measuring.append(time.monotonic() - started)
        rows.append(Timing("reset: every agent answered", replies, "no process restarts"))
        rows.append(Timing("reset: until the tracker measures again", measuring))
        faults: list[tuple[float, DeviceError]] = []
        arrived = threading.Event()

        def record(fault: DeviceError) -> None:
            faults.append((time.monotonic(), fault))
            arrived.set()

        clients.on_fault(record)
        rows.append(_detect(cell, "tracker/t1", signal.SIGKILL, faults, arrived, "SIGKILL"))
        rows.append(_detect(cell, "robot/r1", signal.SIGSTOP, faults, arrived, "SIGSTOP"))
        cell.kill("robot/r1", signal.SIGCONT)
        clients.close()
    return rows


def _detect(
    cell: SimCell,
    name: str,
    sig: int,
    faults: list[tuple[float, DeviceError]],
    arrived: threading.Event,
    label: str,
) -> Timing:
    faults.clear()
    arrived.clear()
    sent = time.monotonic()
    cell.kill(name, sig)
    deadline = sent + 30.0
    while time.monotonic() < deadline:
        arrived.wait(max(deadline - time.monotonic(), 0.0))
        arrived.clear()
        for t, fault in faults:
            if fault.device == name and isinstance(fault, DeviceLost | DeviceStalled):
                kind = type(fault).__name__
                return Timing(f"{label} {name}: reported", [t - sent], f"as {kind}; lease 1 s")
    return Timing(f"{label} {name}: reported", [], "not reported within 30 s")


def _print(console: Console, rows: list[Timing]) -> None:
    table = Table(title="The simulated cell as processes: start, reset, fault detection (s)")
    for column in ("what", "runs", "min", "median", "max", "note"):
        table.add_column(column, justify="left" if column in ("what", "note") else "right")
    for row in rows:
        values = row.seconds
        cells = [f"{f(values):.3f}" if values else "-" for f in (min, statistics.median, max)]
        table.add_row(row.what, str(len(values)), *cells, row.note)
    console.print(table)


def main(starts: int = 3, resets: int = 5, console: Console | None = None) -> None:
    console = console or Console()
    rows = [measure_startup(starts), *measure_in_one_cell(resets)]
    _print(console, rows)
