"""Reaching the cell: the agents already on the bus, or a simulated cell started here.

``cell execute`` connects as a client of the cell's router (`deploy/controller.json5`),
with the controller's certificate from the cell's keys (``--keys``). With ``--connect``
it goes where it is told. Without, it looks for agents of the cell at the router of the
shipped config (over TLS, when this host has the keys) and at a ``cell sim`` on this
host (`cell.launcher.SIM_ENDPOINT`); if none answer, and neither ``--no-sim`` nor keys
were given, it starts the simulated cell itself (`cell.launcher.SimCell`, on loopback
without TLS, and says so), so that a fresh clone's ``cell execute tasks/hexapod.xml``
just works. The controller holds a liveliness token of its own,
``alive/controller/<host>-<pid>``, and the cell's lease (`cell.safety.lease`) before
anything moves: a second ``cell execute`` is refused at once, told who holds the cell and
since when.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from cell.bus import BusConfigError, BusOptions, check_keys, deploy_config, open_session
from cell.bus.config import default_keys_dir, is_secure
from cell.controller.clock import Clock
from cell.controller.errors import ControllerError
from cell.controller.events import BusEvents
from cell.protocol import DeviceId
from cell.protocol.access import identity

if TYPE_CHECKING:
    from cell.bus import Bus
    from cell.celldesc import CellDescription
    from cell.clients import CellClients
    from cell.simtruth import TruthMonitor

IDENTITY = identity(DeviceId("controller", "main"))
"""Every controller presents the controller's certificate; its liveliness id is its own."""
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
    keys: Path | None = None
    """The cell's keys this controller used, for the processes it starts (the recorder)."""


def default_endpoints(bus: BusOptions | None = None) -> list[str]:
    """The router the controller's config connects to (shipped: ``tls/localhost:7447``)."""
    file = bus.config if bus is not None and bus.config is not None else None
    config = zenoh.Config.from_file(str(file or deploy_config("controller")))
    return list(json.loads(config.get_json("connect/endpoints")))


def _has_keys(bus: BusOptions) -> str | None:
    """None when this host has the controller's keys, else why not."""
    if bus.tls is not None:
        return None
    try:
        check_keys(bus.keys or default_keys_dir(), bus.identity or IDENTITY)
    except BusConfigError as exc:
        return str(exc)
    return None


@contextmanager
def connect_cell(
    cell: CellDescription,
    *,
    bus: BusOptions,
    no_sim: bool,
    seed: int | None,
    runs_dir: Path,
    say: Callable[[str], None],
    run: str = "",
) -> Iterator[ConnectedCell]:
    """Open the bus to the cell's agents (or a simulated cell started here) and the clients,
    holding the cell's lease for ``run``."""
    from cell.clients import CellClients, CellHeld, DeviceError
    from cell.launcher import SimCell

    with ExitStack() as stack:
        started_here = False
        options = bus
        if bus.connect:
            endpoints = list(bus.connect)
        else:
            endpoints, options, sim_needed = _find_cell(cell, bus, no_sim, say)
            if sim_needed:
                sim = stack.enter_context(SimCell(cell, seed=seed, runs_dir=runs_dir))
                endpoints, options, started_here = [sim.endpoint], sim.bus, True
                say(f"simulated cell at {sim.endpoint}: {sim.transport}")
        if seed is not None and not started_here:
            say(f"--seed {seed} applies only to a simulated cell started here; ignored")
        try:
            session = stack.enter_context(
                open_session(
                    options.config or deploy_config("controller"),
                    cell_id=cell.id,
                    name="controller",
                    **{**options.session_args(IDENTITY), "connect": endpoints},
                )
            )
        except BusConfigError as exc:
            raise ConnectError(str(exc)) from exc
        if not started_here:
            say(f"controller on {', '.join(endpoints)}: {session.transport}")
        try:
            clients = CellClients.connect(session, cell, timeout_s=CONNECT_TIMEOUT_S, run=run)
        except CellHeld as exc:
            raise ConnectError(f"cell {cell.id!r} at {', '.join(endpoints)}: {exc.reason}") from exc
        except DeviceError as exc:
            raise ConnectError(f"cell {cell.id!r} at {', '.join(endpoints)}: {exc}") from exc
        stack.callback(clients.close)
        truth = None
        if clients.sim is not None:
            from cell.simtruth import TruthMonitor

            truth = TruthMonitor(session)
            stack.callback(truth.close)
        yield ConnectedCell(
            clients,
            truth,
            BusEvents(session),
            endpoints,
            started_here,
            session,
            keys=options.keys if any(is_secure(e) for e in endpoints) else None,
        )


def _find_cell(
    cell: CellDescription, bus: BusOptions, no_sim: bool, say: Callable[[str], None]
) -> tuple[list[str], BusOptions, bool]:
    """Without --connect: the endpoints where the cell's agents answer, and how to reach them.

    The plant's router first, over TLS, when this host has the controller's keys; then a
    ``cell sim`` on this host. The last item says that nothing answered and a simulated
    cell may be started here; with keys or --no-sim that is an error instead.
    """
    from cell.launcher import SIM_ENDPOINT, agents_reachable

    tried: list[str] = []
    plant = default_endpoints(bus)
    missing = _has_keys(bus)
    if missing is None:
        for endpoint in plant:
            if agents_reachable(endpoint, cell.id, PROBE_TIMEOUT_S, bus):
                return [endpoint], bus, False
        tried += plant
    else:
        tried.append(f"{', '.join(plant)} (not tried: {missing.partition(':')[0]})")
    local = BusOptions()
    if agents_reachable(SIM_ENDPOINT, cell.id, PROBE_TIMEOUT_S, local):
        return [SIM_ENDPOINT], local, False
    tried.append(SIM_ENDPOINT)
    where = " or ".join(tried)
    explicit = bus.keys is not None or bus.tls is not None
    if no_sim or explicit:
        hint = f" ({missing})" if missing is not None and explicit else ""
        raise ConnectError(
            f"no agents of cell {cell.id!r} answer at {where}{hint}: start them (`cell sim` "
            "for the simulated cell, `cell agent ...` on the plant) or pass --connect with "
            "the router's endpoint"
        )
    say(
        f"no agents of cell {cell.id!r} answer at {where}: starting the simulated cell here "
        "(router and agents as processes; `cell sim` runs it alone)"
    )
    return [], bus, True
