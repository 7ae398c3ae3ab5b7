"""The master controller: runs task sequences on the cell, each precise motion closed through
the tracker, journalled as it happens and reported at the end (``cell execute``)."""

from __future__ import annotations

from cell.controller.chain import PointChain, Relation, Relations
from cell.controller.context import ControllerContext, ControllerSettings, PlantState
from cell.controller.errors import ControllerError
from cell.controller.events import BusEvents, Events, EventSink
from cell.controller.executor import Executor, RunResult, SetupError
from cell.controller.handlers import CORE_HANDLERS, ControllerHandler, bind_core_handlers
from cell.controller.motion import CompensatedMotion, move_point, move_point_by
from cell.controller.session import ExecuteOptions, execute, make_executor
from cell.controller.watchdog import Watchdog

__all__ = [
    "CORE_HANDLERS",
    "BusEvents",
    "CompensatedMotion",
    "ControllerContext",
    "ControllerError",
    "ControllerHandler",
    "ControllerSettings",
    "EventSink",
    "Events",
    "ExecuteOptions",
    "Executor",
    "PlantState",
    "PointChain",
    "Relation",
    "Relations",
    "RunResult",
    "SetupError",
    "Watchdog",
    "bind_core_handlers",
    "execute",
    "make_executor",
    "move_point",
    "move_point_by",
]
