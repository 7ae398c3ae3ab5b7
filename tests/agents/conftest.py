"""The controller's side of a module's simulated cell: its session and its clients.

A module that drives a simulated cell as processes defines the fixture ``simcell``.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from cell.bus import Bus, deploy_config, open_session
from cell.clients import CellClients
from cell.launcher import SimCell


@pytest.fixture(scope="module")
def bus(simcell: SimCell) -> Iterator[Bus]:
    """The controller's session on the module's simulated cell."""
    with open_session(
        deploy_config("controller"), cell_id=simcell.cell.id, name="controller",
        connect=[simcell.endpoint],
    ) as bus:  # fmt: skip
        yield bus


@pytest.fixture(scope="module")
def clients(simcell: SimCell, bus: Bus) -> Iterator[CellClients]:
    clients = CellClients.connect(bus, simcell.cell, timeout_s=30.0)
    yield clients
    clients.close()
