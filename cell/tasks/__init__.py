"""Task types: models in SI with their preconditions, the handler lifecycle, the registry."""

from __future__ import annotations

from cell.tasks.checks import Environment, ModuleCondition, Problem, SequenceState, check_sequence
from cell.tasks.core import (
    CORE_TASKS,
    AdjustTask,
    CalibrateTask,
    DockTask,
    DrillTask,
    LockTask,
    MessageTask,
    MoveTask,
    ProbeTask,
    UndockTask,
    UnlockTask,
)
from cell.tasks.handler import TaskContext, TaskHandler, TaskStatus
from cell.tasks.model import CORE_NAMESPACE, CompensatedTask, ControlPoint, TaskModel
from cell.tasks.path import PathPoint, PolylineTask
from cell.tasks.plant import SimAction
from cell.tasks.references import DrillFrame, Hole, Location, Offset, References
from cell.tasks.registry import ENTRY_POINT_GROUP, TaskRegistry, TaskType, TaskTypeError
from cell.tasks.sequence import TaskSequence

__all__ = [
    "CORE_NAMESPACE",
    "CORE_TASKS",
    "ENTRY_POINT_GROUP",
    "AdjustTask",
    "CalibrateTask",
    "CompensatedTask",
    "ControlPoint",
    "DockTask",
    "DrillFrame",
    "DrillTask",
    "Environment",
    "Hole",
    "Location",
    "LockTask",
    "MessageTask",
    "ModuleCondition",
    "MoveTask",
    "Offset",
    "PathPoint",
    "PolylineTask",
    "ProbeTask",
    "Problem",
    "References",
    "SequenceState",
    "SimAction",
    "TaskContext",
    "TaskHandler",
    "TaskModel",
    "TaskRegistry",
    "TaskSequence",
    "TaskStatus",
    "TaskType",
    "TaskTypeError",
    "UndockTask",
    "UnlockTask",
    "check_sequence",
]
