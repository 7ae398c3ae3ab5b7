"""Task types: models in SI with their preconditions, the handler lifecycle, the registry."""

from __future__ import annotations

from cell.tasks.calibrations import (
    CALIBRATION_TASKS,
    CalibrateAdapterTask,
    CalibrateBushingTask,
    CalibrateChuckTask,
    CalibrateFrameTask,
)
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
from cell.tasks.path import BallbarTask, PathSegment, PathTask, RealtimeTask
from cell.tasks.plant import SimAction
from cell.tasks.polyline import PathPoint, PolylineTask
from cell.tasks.references import DrillFrame, Hole, Location, Offset, References
from cell.tasks.registry import ENTRY_POINT_GROUP, TaskRegistry, TaskType, TaskTypeError
from cell.tasks.sequence import TaskSequence
from cell.tasks.verify import VerifyTask

__all__ = [
    "CALIBRATION_TASKS",
    "CORE_NAMESPACE",
    "CORE_TASKS",
    "ENTRY_POINT_GROUP",
    "AdjustTask",
    "BallbarTask",
    "CalibrateAdapterTask",
    "CalibrateBushingTask",
    "CalibrateChuckTask",
    "CalibrateFrameTask",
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
    "PathSegment",
    "PathTask",
    "PolylineTask",
    "ProbeTask",
    "Problem",
    "RealtimeTask",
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
    "VerifyTask",
    "check_sequence",
]
