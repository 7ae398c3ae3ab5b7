"""The controller's proxies of the cell's devices: deadlines, presence, typed errors.

`CellClients.connect(bus, cell)` gives a `Tracker`, a `Robot`, a `Plc` and a `Module` per
module, and a `SimOperator` when the cell is simulated. The same API serves agents that
are local or remote, simulated or real.
"""

from cell.clients.base import DEFAULT_STALE_S, DeviceClient
from cell.clients.cell import CellClients, controller_id
from cell.clients.errors import (
    BeamBroken,
    CellHeld,
    ControllerFault,
    DeviceDeadline,
    DeviceError,
    DeviceLost,
    DeviceRefused,
    DeviceStalled,
    EStopActive,
    ProvenanceError,
)
from cell.clients.module import Module
from cell.clients.plc import Plc
from cell.clients.robot import Robot
from cell.clients.sim import SimOperator, simulated
from cell.clients.tracker import Tracker

__all__ = [
    "DEFAULT_STALE_S",
    "BeamBroken",
    "CellClients",
    "CellHeld",
    "ControllerFault",
    "DeviceClient",
    "DeviceDeadline",
    "DeviceError",
    "DeviceLost",
    "DeviceRefused",
    "DeviceStalled",
    "EStopActive",
    "Module",
    "Plc",
    "ProvenanceError",
    "Robot",
    "SimOperator",
    "Tracker",
    "controller_id",
    "simulated",
]
