"""The shape of every core task handler: bounded steps, typed stops, a controlled end."""

from __future__ import annotations

import logging
from abc import abstractmethod
from collections.abc import Iterator
from typing import TypeVar, cast

from cell.clients import DeviceError, EStopActive
from cell.controller.chain import REFLECTOR_MOUNTS, Need
from cell.controller.context import ControllerContext, PlantState
from cell.controller.errors import AbortError, ControllerError
from cell.report import Residual
from cell.store import StoreError
from cell.tasks.handler import TaskContext, TaskHandler, TaskStatus
from cell.tasks.model import TaskModel

T = TypeVar("T", bound=TaskModel)
log = logging.getLogger(__name__)


class ControllerHandler(TaskHandler[T]):
    """A core task as a generator of bounded steps.

    `steps` yields after each bounded piece of work (a motion, one compensation
    iteration, one PLC request); `update` runs one piece per tick. A device error, a
    controller error or the watchdog's stop ends the task: FAILED, or ABORTED for the
    operator's abort and the e-stop, with the reason in ``error`` and its kind in
    ``error_code``. `terminate` then brings the robot to a controlled stop.
    """

    def __init__(self, task: T, index: int) -> None:
        super().__init__(task, index)
        self.error_code: str | None = None
        self._steps: Iterator[None] | None = None

    @property
    def ctx(self) -> ControllerContext:
        return cast(ControllerContext, self.context)

    def setup(self, context: TaskContext) -> None:
        if not isinstance(context, ControllerContext):
            raise TypeError(f"{self.task.label} runs only in the cell controller's context")
        super().setup(context)
        self.prepare()

    def prepare(self) -> None:
        """Check before the run that what the task needs exists; raise with the reason."""

    def needs(self, plant: PlantState) -> list[Need]:
        """The calibrated relations the task's result rests on, with the plant as the tasks
        before it leave it; the run is refused before it starts if one is nominal."""
        return []

    def calibrates(self, plant: PlantState) -> list[Need]:
        """The relations this task calibrates, for the tasks after it."""
        return []

    @abstractmethod
    def steps(self) -> Iterator[None]:
        """The task's work, yielding between bounded steps."""

    def initialise(self) -> None:
        self._steps = self.steps()

    def update(self) -> TaskStatus:
        assert self._steps is not None
        try:
            self.ctx.check()
            next(self._steps)
        except StopIteration:
            return TaskStatus.COMPLETED
        except (DeviceError, ControllerError) as exc:
            return self._stopped_by(exc)
        except StoreError as exc:  # the disk filled up: the run must end, journalled
            self.error, self.error_code = f"the journal could not be written: {exc}", "journal"
            return TaskStatus.FAILED
        except Exception as exc:  # a defect, not the cell: its traceback goes to the log
            log.exception("%s: internal error", self.task.label)
            self.error = f"internal error: {type(exc).__name__}: {exc} (traceback in the log)"
            self.error_code = "internal"
            return TaskStatus.FAILED
        return TaskStatus.RUNNING

    def _stopped_by(self, exc: DeviceError | ControllerError) -> TaskStatus:
        watchdog = self.ctx.watchdog
        if isinstance(exc, DeviceError) and exc is not watchdog.fault:
            self.ctx.fault(exc, self.index)  # the watchdog journals its own
        self.error, self.error_code = str(exc), exc.code
        outside = watchdog.reason()
        if outside is not None and exc is not watchdog.fault and not isinstance(exc, AbortError):
            # This call failed because the watchdog stopped the robot: say why it did.
            self.error = f"{outside} (then {exc})"
            self.error_code = watchdog.fault.code if watchdog.fault is not None else "aborted"
        if watchdog.aborted or isinstance(exc, AbortError | EStopActive):
            return TaskStatus.ABORTED
        return TaskStatus.FAILED

    def terminate(self, new_status: TaskStatus) -> None:
        if new_status is TaskStatus.COMPLETED:
            return
        try:
            self.make_safe()
        finally:
            try:
                self.ctx.clients.robot.stop()
            except DeviceError as exc:  # a lost robot: its own controller stops it
                self.ctx.note(f"could not stop the robot: {exc}", self.index, level="warning")
            self._close_steps()

    def _close_steps(self) -> None:
        """Run the ``finally`` clauses of steps stopped between ticks (soft servo off, the
        loop's last figures)."""
        if self._steps is None:
            return
        close = getattr(self._steps, "close", None)
        try:
            if close is not None:
                close()
        except Exception as exc:
            self.ctx.note(f"cleanup after the stop failed: {exc}", self.index, level="warning")

    def make_safe(self) -> None:
        """Task-specific safe state on failure (e.g. drill feed and spindle off)."""


def residual_of(position_m: float, rotation_rad: float) -> Residual:
    return Residual(position_m=position_m, rotation_rad=rotation_rad)


def mount_of(plant: PlantState) -> str:
    """The robot mount the reflector is on (c2 when it is elsewhere: the task then fails)."""
    return plant.reflector_on if plant.reflector_on in REFLECTOR_MOUNTS else "c2"


def robot_needs(plant: PlantState, point: str | None = None) -> list[Need]:
    """What a motion measured through the reflector on the robot rests on: T_world_base,
    T_flange_reflector and, for a clamped capto or a tool's tip through it (the spindle's
    ``tcp``), the chuck's relation (eq. 6.19)."""
    mount = mount_of(plant)
    needs = [Need("T_world_base"), Need("T_flange_reflector", mount=mount)]
    if point in ("capto", "tcp"):
        needs.append(Need(f"T_{mount}_capto"))
    elif point == "bushing":
        needs.append(Need("T_reflector_bushing", mount=mount))
    return needs
