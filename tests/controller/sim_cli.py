"""``cell`` whose device layer is the in-process simulated cell (`devices.inproc`).

Run as ``python tests/controller/sim_cli.py execute ...`` with the repository on
PYTHONPATH: the real command line, the real controller, the simulated cell in-process
instead of agents on a bus. ``CELL_TEST_FAULT=lose:<device>:<task index>`` loses a device
at that task's first compensation iteration.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from cell.controller import session
from cell.controller.connection import ConnectedCell
from devices.inproc import SimCellClients, connect_inproc


class FaultOnEvent:
    """An event sink that loses a device at a task's first compensation iteration."""

    def __init__(self, spec: str) -> None:
        verb, device, index = spec.split(":")
        if verb != "lose":
            raise ValueError(f"CELL_TEST_FAULT: unknown fault {spec!r}")
        self.clients: SimCellClients | None = None
        self.device, self.index = device, int(index)

    def publish(self, event: object) -> None:
        clients = self.clients
        if clients is None or getattr(event, "event", "") != "compensation_iteration":
            return
        lost = clients.faults.lost
        if getattr(event, "task_index", None) == self.index and self.device not in lost:
            print(f"test: {self.device} vanishes", file=sys.stderr, flush=True)
            clients.lose(self.device)


@contextmanager
def connect_for_tests(cell: Any, **kw: Any) -> Iterator[ConnectedCell]:
    fault = os.environ.get("CELL_TEST_FAULT")
    events = FaultOnEvent(fault) if fault else None
    with connect_inproc(cell, events=events, **kw) as connected:
        if events is not None:
            events.clients = connected.clients  # type: ignore[assignment]
        yield connected


session.connect_cell = connect_for_tests  # type: ignore[assignment]

from cell.cli import main  # noqa: E402

main()
