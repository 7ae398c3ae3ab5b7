"""The lifecycle of a running task: set up, tick until done, stop, report (as py_trees)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from datetime import UTC, datetime
from enum import StrEnum
from typing import Generic, Literal, Protocol, TypeVar

from cell.operator import Operator
from cell.report import (
    BallbarReport,
    RealtimeReport,
    Residual,
    RestReport,
    TaskReport,
    VerifiedItem,
)
from cell.store import Store
from cell.tasks.model import TaskModel
from cell.tasks.plant import SimAction
from cell.tasks.sequence import TaskSequence
from cell.uncertainty import PointUncertainty


class TaskStatus(StrEnum):
    PENDING = "pending"  # not yet ticked (py_trees INVALID)
    RUNNING = "running"
    COMPLETED = "completed"
    FAILED = "failed"
    ABORTED = "aborted"  # stopped from outside: operator, e-stop, a lost device

    @property
    def done(self) -> bool:
        return self not in (TaskStatus.PENDING, TaskStatus.RUNNING)


class TaskContext(Protocol):
    """What the controller gives every handler at `TaskHandler.setup`.

    The controller's own context adds the device clients; a handler that needs
    them types its context accordingly.
    """

    @property
    def run_id(self) -> str: ...
    @property
    def sequence(self) -> TaskSequence: ...
    @property
    def store(self) -> Store: ...
    @property
    def operator(self) -> Operator: ...
    @property
    def simulation(self) -> bool: ...
    def simulate(self, action: SimAction) -> None:
        """Carry out an operator action in the simulated cell (e.g. mount the reflector)."""
        ...


T = TypeVar("T", bound=TaskModel)


class TaskHandler(ABC, Generic[T]):
    """Runs one task. The executor calls, in order:

    - ``setup(context)`` once before the run: connect to what the task needs
      (device clients, the store); raise with a readable reason if it cannot.
      Nothing moves here and nothing is connected in ``__init__``.
    - ``tick()`` until the status is done. The first tick calls ``initialise``;
      each calls ``update``, which does one bounded step (one compensation
      iteration, one PLC request) and returns the status. It waits on devices
      only with a deadline (only an operator's acknowledgement waits for the
      operator, who can abort); a handler that cannot go on says why in
      ``feedback_message`` and returns FAILED.
    - ``stop(status, reason)`` from outside (operator, e-stop, a lost device):
      ``terminate`` brings the devices to a controlled stop.
    - ``report()`` for the run report: status, duration, and the figures the
      handler set (iterations, residuals, simulation truth).

    An exception escaping ``update`` fails the task with its message, and
    ``terminate`` still runs, so that nothing is left moving.
    """

    def __init__(self, task: T, index: int) -> None:
        self.task = task
        self.index = index
        self.status = TaskStatus.PENDING
        self.feedback_message = ""
        self.error: str | None = None
        self.iterations: int | None = None
        self.residual: Residual | None = None
        self.uncertainty: PointUncertainty | None = None
        self.decision_rule: Literal["simple", "guarded"] | None = None
        self.truth_residual: Residual | None = None
        self.truth_loop_residual: Residual | None = None
        self.truth_hole_position_error_m: float | None = None
        self.declared_payload_kg: float | None = None
        self.feedforward_m: float | None = None
        self.tolerance: Residual | None = None
        self.truth_verified: Residual | None = None
        self.verified: list[VerifiedItem] = []
        self.uncertainty_k2: Residual | None = None
        self.realtime: RealtimeReport | None = None
        self.rest: RestReport | None = None
        self.truth_ballbar: BallbarReport | None = None
        self.saved: list[str] = []
        self._context: TaskContext | None = None
        self._started_at: datetime | None = None
        self._finished_at: datetime | None = None
        self._t0 = 0.0
        self._duration_s: float | None = None

    @property
    def context(self) -> TaskContext:
        if self._context is None:
            raise RuntimeError(f"{self.task.label}: setup() was not called before the run")
        return self._context

    # -- lifecycle -------------------------------------------------------------------
    def setup(self, context: TaskContext) -> None:
        """Keep the context; subclasses connect to their devices here (call super first)."""
        self._context = context

    def initialise(self) -> None:
        """Called by the first tick, before the first ``update``."""

    @abstractmethod
    def update(self) -> TaskStatus:
        """One bounded step of work; RUNNING until the task is done."""

    def terminate(self, new_status: TaskStatus) -> None:
        """Leave the devices safe: called once, when the task completes, fails or is stopped."""

    def tick(self) -> TaskStatus:
        if self.status.done:
            return self.status
        try:
            if self.status is TaskStatus.PENDING:
                self._begin()
                self.initialise()
            status = self.update()
        except Exception as exc:  # a failing handler must still stop its devices
            self.error = str(exc) or type(exc).__name__
            status = TaskStatus.FAILED
        if status.done:
            self._finish(status)
        return self.status

    def _begin(self) -> None:
        self._started_at = datetime.now(UTC)
        self._t0 = time.monotonic()
        self.status = TaskStatus.RUNNING

    def stop(self, new_status: TaskStatus = TaskStatus.ABORTED, reason: str | None = None) -> None:
        """Stop from outside; a task that had not started is reported as ``new_status`` too."""
        if self.status.done:
            return
        if reason is not None:
            self.error = reason
        if self.status is TaskStatus.PENDING:
            self._begin()
        self._finish(new_status)

    def _finish(self, status: TaskStatus) -> None:
        if status is TaskStatus.FAILED and self.error is None:
            self.error = self.feedback_message or f"{self.task.label} failed"
        self.status = status
        self._finished_at = datetime.now(UTC)
        self._duration_s = time.monotonic() - self._t0
        try:
            self.terminate(status)
        except Exception as exc:
            self.status = TaskStatus.FAILED
            self.error = f"{self.error + '; ' if self.error else ''}stopping failed: {exc}"

    def run(
        self,
        should_stop: Callable[[], str | None] = lambda: None,
        stopped_as: Callable[[], TaskStatus] = lambda: TaskStatus.ABORTED,
    ) -> TaskStatus:
        """Tick until done; ``should_stop`` returns a reason to stop, checked between ticks,
        and the task then ends as ``stopped_as()`` says (ABORTED unless told)."""
        while not self.tick().done:
            reason = should_stop()
            if reason is not None:
                self.stop(stopped_as(), reason)
        return self.status

    # -- report ------------------------------------------------------------------------
    def report(self) -> TaskReport:
        return TaskReport(
            index=self.index,
            id=self.task.id,
            type=self.task.type_name(),
            sourceline=self.task.sourceline,
            status=self.status.value if self.status.done else "not_run",
            started_at=self._started_at,
            finished_at=self._finished_at,
            duration_s=self._duration_s,
            iterations=self.iterations,
            residual=self.residual,
            uncertainty=self.uncertainty,
            decision_rule=self.decision_rule,
            truth_residual=self.truth_residual,
            truth_loop_residual=self.truth_loop_residual,
            truth_hole_position_error_m=self.truth_hole_position_error_m,
            tolerance=self.tolerance,
            truth_verified=self.truth_verified,
            verified=list(self.verified),
            uncertainty_k2=self.uncertainty_k2,
            realtime=self.realtime,
            rest=self.rest,
            truth_ballbar=self.truth_ballbar,
            saved=list(self.saved),
            error=self.error,
            declared_payload_kg=self.declared_payload_kg,
            feedforward_m=self.feedforward_m,
        )
