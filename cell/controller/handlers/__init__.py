"""The handlers of the core task types, bound into a task registry by `bind_core_handlers`."""

from __future__ import annotations

from typing import Any

from cell.controller.handlers.adjust import AdjustHandler
from cell.controller.handlers.base import ControllerHandler
from cell.controller.handlers.calibrate import CalibrateHandler
from cell.controller.handlers.calibrations import (
    CalibrateAdapterHandler,
    CalibrateBushingHandler,
    CalibrateChuckHandler,
    CalibrateFrameHandler,
)
from cell.controller.handlers.dock import DockHandler
from cell.controller.handlers.drill import DrillHandler
from cell.controller.handlers.lock import LockHandler, UnlockHandler
from cell.controller.handlers.message import ControllerMessageHandler
from cell.controller.handlers.move import MoveHandler
from cell.controller.handlers.path import BallbarHandler, PathHandler
from cell.controller.handlers.polyline import PolylineHandler
from cell.controller.handlers.probe import ProbeHandler
from cell.controller.handlers.undock import UndockHandler
from cell.controller.handlers.verify import VerifyHandler
from cell.tasks import (
    AdjustTask,
    BallbarTask,
    CalibrateAdapterTask,
    CalibrateBushingTask,
    CalibrateChuckTask,
    CalibrateFrameTask,
    CalibrateTask,
    DockTask,
    DrillTask,
    LockTask,
    MessageTask,
    MoveTask,
    PathTask,
    PolylineTask,
    ProbeTask,
    TaskHandler,
    TaskModel,
    TaskRegistry,
    UndockTask,
    UnlockTask,
    VerifyTask,
)

CORE_HANDLERS: dict[type[TaskModel], type[TaskHandler[Any]]] = {
    CalibrateTask: CalibrateHandler,
    MessageTask: ControllerMessageHandler,
    ProbeTask: ProbeHandler,
    MoveTask: MoveHandler,
    AdjustTask: AdjustHandler,
    DockTask: DockHandler,
    UnlockTask: UnlockHandler,
    LockTask: LockHandler,
    UndockTask: UndockHandler,
    DrillTask: DrillHandler,
    PolylineTask: PolylineHandler,
    CalibrateAdapterTask: CalibrateAdapterHandler,
    CalibrateFrameTask: CalibrateFrameHandler,
    CalibrateBushingTask: CalibrateBushingHandler,
    CalibrateChuckTask: CalibrateChuckHandler,
    VerifyTask: VerifyHandler,
    PathTask: PathHandler,
    BallbarTask: BallbarHandler,
}


def bind_core_handlers(registry: TaskRegistry) -> TaskRegistry:
    """Bind the controller's handler of every core task type; plug-ins keep their own."""
    for model, handler in CORE_HANDLERS.items():
        registry.bind_handler(model, handler)
    return registry


__all__ = ["CORE_HANDLERS", "ControllerHandler", "bind_core_handlers"]
