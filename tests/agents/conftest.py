"""The simulated cell as processes, shared by the agents' tests that leave it as they found it.

Each such test starts from a ``reset`` to a seed; tests that kill or freeze agents for good
start a cell of their own. It runs with the description's seed: an agent restarted after a
kill (`SimCell.restart`) comes back with that seed, so a test that restarts one resets the
cell to it first.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from cell.bus import Bus, deploy_config, open_session
from cell.clients import CellClients
from cell.launcher import SimCell


@pytest.fixture(scope="package")
def simcell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimCell]:
    with SimCell(runs_dir=tmp_path_factory.mktemp("simcell")) as cell:
        yield cell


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
