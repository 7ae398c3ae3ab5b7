"""Who may do what on the bus: one identity per role and device, and the keys each may write.

Every process of a cell has an identity: ``controller``, ``dashboard``, ``router``, and one
per device, ``<kind>-<id>`` (``tracker-t1``, ``robot-r1``, ``plc-p1``, ``module-hexapod-1``).
It is the common name of the process's certificate (`cell keys init`) and the subject of
the router's access control (`cell.bus.acl`). `grants` says, from the key tree of this
package, what each identity may do besides reading:

- a device publishes its state and events, serves its commands (`COMMANDS`) and holds its
  own liveliness token; only the PLC publishes the e-stop; a robot publishes its real-time
  loop's state;
- the controller queries every device command, publishes the controller events and the
  robots' heartbeats (`cell.safety.lease`) and holds a controller token; the dashboard
  only reads and holds a dashboard token;
- under ``sim/`` (only when the cell is simulated): each sim agent publishes bodies and its
  own truth, holds its sim token and serves its kind's simulation commands
  (`SIM_SERVERS`), which only the controller queries.

Reading (subscribing, watching and querying liveliness) is open to every identity of the
cell. A key family added to `Keys` without a grant here fails
``tests/test_access.py``, so a new key cannot be left open or shut by omission.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from typing import NamedTuple

from cell.protocol.commands import COMMANDS, SIM_COMMANDS, SIM_STATE_MODELS, STATE_MODELS
from cell.protocol.keys import DEVICE_KINDS, DeviceId, Keys

__all__ = [
    "CONTROLLER",
    "DASHBOARD",
    "ROUTER",
    "SIM_SERVERS",
    "Action",
    "Grant",
    "device_of",
    "grants",
    "identities",
    "identity",
]

CONTROLLER = "controller"
DASHBOARD = "dashboard"
ROUTER = "router"

SIM_SERVERS: dict[str, tuple[str, ...]] = {
    "mount_reflector": ("tracker",),
    "place_smr": ("tracker",),
    "break_beam": ("tracker",),
    "mount_tool": ("robot",),
    "reset": DEVICE_KINDS,
}
"""The device kinds whose sim agents serve each simulation command (`SIM_COMMANDS`)."""


class Action(StrEnum):
    """What an identity does on a key, besides reading it."""

    PUBLISH = "publish"  # put samples
    SERVE = "serve"  # declare a queryable and reply
    QUERY = "query"  # send queries
    TOKEN = "token"  # declare a liveliness token


class Grant(NamedTuple):
    """``identity`` may ``action`` on ``key`` (a key expression); ``simulation``: only then."""

    identity: str
    action: Action
    key: str
    simulation: bool = False


def identity(device: DeviceId) -> str:
    """The identity of a device agent, ``<kind>-<id>``; ``controller`` and ``dashboard`` as is.

    Any controller or dashboard shares its role's identity (``controller/ops-1`` is
    ``controller``).
    """
    if device.kind in (CONTROLLER, DASHBOARD):
        return device.kind
    Keys("x").state(device)  # checks kind and id
    return f"{device.kind}-{device.id}"


def device_of(name: str, devices: Iterable[DeviceId]) -> DeviceId | None:
    """The device whose identity is ``name``, or None (controller, dashboard, router)."""
    return next((d for d in devices if identity(d) == name), None)


def identities(devices: Iterable[DeviceId]) -> list[str]:
    """Every identity of a cell with these devices: router, controller, dashboard, devices."""
    return [ROUTER, CONTROLLER, DASHBOARD, *(identity(d) for d in devices)]


def _check_kinds() -> None:
    kinds = set(DEVICE_KINDS)
    for name, table in (("STATE_MODELS", STATE_MODELS), ("SIM_STATE_MODELS", SIM_STATE_MODELS)):
        if set(table) != kinds:
            raise KeyError(f"{name} covers {sorted(table)}, the device kinds are {sorted(kinds)}")
    missing = sorted(set(SIM_COMMANDS) - set(SIM_SERVERS))
    if missing:
        raise KeyError(
            f"simulation command(s) {', '.join(missing)} have no server in "
            "cell.protocol.access.SIM_SERVERS: say which sim agents answer them"
        )


def grants(cell_id: str, devices: Iterable[DeviceId], *, simulation: bool) -> list[Grant]:
    """What each identity of the cell may do besides reading, from the key tree.

    ``devices`` are the cell's devices (`cell.celldesc.cell_devices`). With
    ``simulation`` the grants on ``sim/**`` are included (flagged ``simulation``);
    without, nobody may write anything there.
    """
    _check_kinds()
    keys = Keys(cell_id)
    devices = list(devices)
    out: list[Grant] = []

    def grant(who: str, action: Action, key: str, sim: bool = False) -> None:
        if sim and not simulation:
            return
        out.append(Grant(who, action, key, sim))

    for device in devices:
        me = identity(device)
        grant(me, Action.PUBLISH, keys.state(device))
        grant(me, Action.PUBLISH, keys.event(device))
        grant(me, Action.TOKEN, keys.alive(device))
        for kind, verb in COMMANDS:
            if kind == device.kind:
                grant(me, Action.SERVE, keys.cmd(device, verb))
                grant(CONTROLLER, Action.QUERY, keys.cmd(device, verb))
        if device.kind == "plc":
            grant(me, Action.PUBLISH, keys.estop())
        if device.kind == "robot":  # the lease holder's heartbeat (cell.safety.lease)
            grant(CONTROLLER, Action.PUBLISH, keys.heartbeat(device))
            grant(me, Action.PUBLISH, keys.realtime(device))  # its real-time loop's state
        grant(me, Action.PUBLISH, keys.sim_state(device), sim=True)
        grant(me, Action.PUBLISH, keys.sim_bodies(), sim=True)
        grant(me, Action.TOKEN, keys.sim_alive(device), sim=True)
        for verb in SIM_COMMANDS:
            if device.kind in SIM_SERVERS[verb]:
                grant(me, Action.SERVE, keys.sim_cmd(verb), sim=True)
    grant(CONTROLLER, Action.PUBLISH, keys.controller_event())
    grant(CONTROLLER, Action.TOKEN, keys.alive_kind(CONTROLLER))
    grant(DASHBOARD, Action.TOKEN, keys.alive_kind(DASHBOARD))
    for verb in SIM_COMMANDS:
        grant(CONTROLLER, Action.QUERY, keys.sim_cmd(verb), sim=True)
    return out
