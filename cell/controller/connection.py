"""Reaching the cell: the agents already on the bus, or a simulated cell started here.

``cell execute`` connects as a client of the cell's router (`deploy/controller.json5`).
With ``--connect`` it goes where it is told; without, it looks for agents of the cell at
the router of the shipped config, and if none answer (and ``--no-sim`` is not given) it
starts the simulated cell itself (`cell.launcher.SimCell`), so that a fresh clone's
``cell execute tasks/hexapod.xml`` just works. The controller holds a liveliness token of
its own, ``alive/controller/<host>-<pid>``, and the cell's lease (`cell.safety.lease`)
before anything moves: a second ``cell execute`` is refused at once, told who holds the
cell and since when.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cell.bus import BusConfigError, deploy_config, make_config, open_session
from cell.controller.clock import Clock
from cell.controller.errors import ControllerError
from cell.controller.events import BusEvents

if TYPE_CHECKING:
    from cell.bus import Bus
    from cell.celldesc import CellDescription
    from cell.clients import CellClients
    from cell.simtruth import TruthMonitor

PROBE_TIMEOUT_S = 1.5
"""How long to look for agents already running before starting the simulated cell."""
CONNECT_TIMEOUT_S = 20.0
"""How long the devices have to show their liveliness tokens."""


class ConnectError(ControllerError):
    code = "connect"


@dataclass
class ConnectedCell:
    """The controller's way into one cell, open for the duration of a run."""

    clients: CellClients
    truth: TruthMonitor | None
    events: BusEvents | None
    endpoints: list[str]
    started_here: bool
    bus: Bus | None = None
    clock: Clock | None = None
    """None: the wall clock. An in-process simulated cell brings its own."""


def default_endpoints() -> list[str]:
    """The router the shipped controller config connects to (``tcp/127.0.0.1:7447``)."""
    config = make_config(deploy_config("controller"))
    return list(json.loads(config.get_json("connect/endpoints")))


@contextmanager
def connect_cell(
    cell: CellDescription,
    *,
    connect: list[str] | None,
    no_sim: bool,
    seed: int | None,
    runs_dir: Path,
    say: Callable[[str], None],
    run: str = "",
) -> Iterator[ConnectedCell]:
    """Open the bus to the cell's agents (or a simulated cell started here) and the clients,
    holding the cell's lease for ``run``."""
    from cell.clients import CellClients, CellHeld, DeviceError
    from cell.launcher import SimCell, agents_reachable

    with ExitStack() as stack:
        started_here = False
        if connect:
            endpoints = list(connect)
        else:
            endpoints = default_endpoints()
            if not any(agents_reachable(ep, cell.id, PROBE_TIMEOUT_S) for ep in endpoints):
                where = ", ".join(endpoints)
                if no_sim:
                    raise ConnectError(
                        f"no agents of cell {cell.id!r} answer at {where}: start them (`cell "
                        "sim` for the simulated cell, `cell agent ...` on the plant) or pass "
                        "--connect with the router's endpoint"
                    )
                say(
                    f"no agents of cell {cell.id!r} answer at {where}: starting the simulated "
                    "cell here (router and agents as processes; `cell sim` runs it alone)"
                )
                sim = stack.enter_context(SimCell(cell, seed=seed, runs_dir=runs_dir))
                endpoints, started_here = [sim.endpoint], True
        if seed is not None and not started_here:
            say(f"--seed {seed} applies only to a simulated cell started here; ignored")
        try:
            bus = stack.enter_context(
                open_session(
                    deploy_config("controller"),
                    cell_id=cell.id,
                    name="controller",
                    connect=endpoints,
                )
            )
        except BusConfigError as exc:
            raise ConnectError(str(exc)) from exc
        try:
            clients = CellClients.connect(bus, cell, timeout_s=CONNECT_TIMEOUT_S, run=run)
        except CellHeld as exc:
            raise ConnectError(f"cell {cell.id!r} at {', '.join(endpoints)}: {exc.reason}") from exc
        except DeviceError as exc:
            raise ConnectError(f"cell {cell.id!r} at {', '.join(endpoints)}: {exc}") from exc
        stack.callback(clients.close)
        truth = None
        if clients.sim is not None:
            from cell.simtruth import TruthMonitor

            truth = TruthMonitor(bus)
            stack.callback(truth.close)
        yield ConnectedCell(clients, truth, BusEvents(bus), endpoints, started_here, bus)
