"""Runs a task sequence on a cell: journal, events, watchdog, one handler per task, the report.

The run is journalled as it happens (`cell.store`): the run's start, each task's start and
end with what it measured, every compensation iteration and every device fault, each
committed before the run goes on, so that after a ``kill -9`` the journal is consistent
up to the last event. A run stops at the first task that does not complete; the tasks
after it are reported ``not_run``. ``resume`` continues a run at its first unfinished task
(`Store.resume_run` refuses a task file that changed) and reports the earlier tasks from
the journal. Every run ends with ``runs/<run-id>/report.json``, written atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from cell.clients import DeviceError
from cell.controller.chain import Relations
from cell.controller.context import ControllerContext, ControllerSettings, PlantState
from cell.controller.errors import ControllerError
from cell.controller.events import Events
from cell.controller.handlers.base import ControllerHandler
from cell.controller.watchdog import Watchdog
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.protocol import (
    RunFinished,
    RunStarted,
    RunTask,
    TaskFailed,
    TaskFinished,
    TaskStarted,
)
from cell.report import CalibrationUsed, RunReport, TaskReport, write_report
from cell.store import new_run_id
from cell.tasks import TaskHandler, TaskRegistry, TaskStatus
from cell.tasks.core import DockTask, LockTask, MessageTask, UndockTask, UnlockTask
from cell.tasks.model import TaskModel
from cell.tasks.sequence import TaskSequence

if TYPE_CHECKING:
    from pathlib import Path

    from cell.celldesc import CellDescription
    from cell.clients import CellClients
    from cell.controller.clock import Clock
    from cell.operator import Operator
    from cell.simtruth import TruthMonitor
    from cell.store import Store, TaskRecord


class SetupError(ControllerError):
    """A task cannot run on this cell as described; found before anything moves."""

    code = "setup"


@dataclass
class RunResult:
    report: RunReport
    report_path: Path
    context: ControllerContext


class Executor:
    """Runs one sequence on one cell. Build it, call `prepare`, then `run` (once)."""

    def __init__(
        self,
        *,
        sequence: TaskSequence,
        cell: CellDescription,
        store: Store,
        clients: CellClients,
        operator: Operator,
        registry: TaskRegistry,
        events: Events,
        clock: Clock,
        watchdog: Watchdog,
        truth: TruthMonitor | None = None,
        settings: ControllerSettings | None = None,
    ) -> None:
        self.sequence = sequence
        self.cell = cell
        self.store = store
        self.clients = clients
        self.registry = registry
        self.events = events
        self.watchdog = watchdog
        self.context = ControllerContext(
            run_id="",
            sequence=sequence,
            store=store,
            operator=operator,
            clients=clients,
            relations=Relations(cell, sequence.references, store),
            events=events,
            clock=clock,
            watchdog=watchdog,
            settings=settings,
            truth=truth,
        )
        self.handlers: list[TaskHandler[Any]] = []
        self.current: int | None = None
        self.first = 0
        self.resumed: str | None = None
        self._new_run_id: str | None = None
        watchdog.on_fault(self._outside_fault)

    def rebuild_simulation(self) -> list[str]:
        """On a simulated cell new to this run, carry out again the instructions of the
        tasks before the first (the reflector's mount, the tool); what was done, per line.

        Raises `SetupError` when the earlier tasks left a module docked: a new cell cannot
        be put back into that.
        """
        from cell.controller.handlers.message import apply_action

        if self.context.plant.docked is not None:
            raise SetupError(
                f"the run stopped with {self.context.plant.docked} docked, which the "
                "simulated cell started here cannot rebuild: resume against the cell that "
                "ran it (--connect its router)"
            )
        done = []
        for task in self.sequence.tasks[: self.first]:
            if isinstance(task, MessageTask):
                for action in task.simulate:
                    try:
                        self.context.simulate(action)
                        apply_action(self.context, action)
                    except DeviceError as exc:
                        raise SetupError(f"{task.label} could not be done again: {exc}") from exc
                    done.append(f"{task.label}: {action.action} {action.body or action.tool}")
        return done

    def _outside_fault(self, error: DeviceError) -> None:
        if self.context.run_id:
            self.context.fault(error, self.current)

    # -- before anything moves ------------------------------------------------------------
    def prepare(self, resume: str | None = None) -> None:
        """Decide the first task and set up every handler; raise `SetupError` if one cannot.

        With ``resume``, the plant state the earlier tasks left is replayed from the file.
        """
        if resume is not None:
            record = self.store.find_run(resume)
            self.resumed = record.run_id
            self.first = self._first_unfinished(record.run_id)
            self.context.plant = _plant_after(self.sequence, self.first)
        self.handlers = []
        for index, task in enumerate(self.sequence.tasks):
            handler = self.registry.handler_for(task, index)
            if index >= self.first:
                try:
                    handler.setup(self.context)
                except (ControllerError, ValueError) as exc:
                    where = self.sequence.where(task)
                    raise SetupError(f"{where}: {task.label}: {exc}") from exc
            self.handlers.append(handler)

    def _first_unfinished(self, run_id: str) -> int:
        first = self.store.first_unfinished_task(run_id)
        return len(self.sequence.tasks) if first is None else first

    # -- the run -------------------------------------------------------------------------
    @property
    def run_id(self) -> str:
        """The run's id: the resumed one, or a new one chosen now (for the recording)."""
        if self.resumed is not None:
            return self.resumed
        if self._new_run_id is None:
            self._new_run_id = new_run_id(self.sequence.source)
        return self._new_run_id

    def run(self) -> RunResult:
        """Run from the first task; returns the report, also written to the run's folder."""
        store, context, sequence = self.store, self.context, self.sequence
        if self.resumed is not None:
            self.first = store.resume_run(self.resumed, sequence.sha256)
            run_id = self.resumed
        else:
            run_id = store.start_run(
                sequence.source,
                sequence.sha256,
                cell_id=self.cell.id,
                simulation=context.simulation,
                task_count=len(sequence.tasks),
                run_id=self.run_id,
            )
        context.run_id = run_id
        self._publish_start()
        failed: TaskHandler[Any] | None = None
        for index in range(self.first, len(sequence.tasks)):
            handler = self.handlers[index]
            if failed is not None:
                break
            self.current = index
            self._run_task(handler)
            if handler.status is not TaskStatus.COMPLETED:
                failed = handler
        self.current = None
        return self._finish(failed)

    def _should_stop(self) -> str | None:
        return self.watchdog.reason() if self.watchdog.aborted else None

    def _run_task(self, handler: TaskHandler[Any]) -> None:
        context, task, index = self.context, handler.task, handler.index
        task_id = context.task_id(index)
        self.store.start_task(
            context.run_id,
            index,
            type=task.type_name(),
            task_id=task.id,
            sourceline=task.sourceline,
        )
        self.events.publish(
            TaskStarted(
                t_s=self.events.now(),
                run_id=context.run_id,
                task_id=task_id,
                task_kind=task.type_name(),
                task_index=index,
            )
        )
        if self.watchdog.reason() is not None:
            handler.stop(
                TaskStatus.ABORTED if self.watchdog.aborted else TaskStatus.FAILED,
                self.watchdog.reason(),
            )
        elif isinstance(handler, ControllerHandler):
            handler.run(self._should_stop)  # a fault reaches it through ctx.check()
        else:  # a plug-in's handler: every outside fault stops it between ticks
            handler.run(
                self.watchdog.reason,
                lambda: TaskStatus.ABORTED if self.watchdog.aborted else TaskStatus.FAILED,
            )
        report = handler.report()
        status = handler.status.value
        code = getattr(handler, "error_code", None) or (
            "aborted" if handler.status is TaskStatus.ABORTED else "failed"
        )
        result = report.model_dump(mode="json", exclude_none=True) | {"error_code": code}
        self.store.finish_task(
            context.run_id,
            index,
            status,
            error=report.error,
            result=result,  # type: ignore[arg-type]
        )
        if handler.status is TaskStatus.COMPLETED:
            residual = report.residual
            self.events.publish(
                TaskFinished(
                    t_s=self.events.now(),
                    run_id=context.run_id,
                    task_id=task_id,
                    task_index=index,
                    duration_s=report.duration_s or 0.0,
                    iterations=report.iterations,
                    eps_p_m=residual.position_m if residual else None,
                    eps_r_rad=residual.rotation_rad if residual else None,
                )
            )
        else:
            self.events.publish(
                TaskFailed(
                    t_s=self.events.now(),
                    run_id=context.run_id,
                    task_id=task_id,
                    task_index=index,
                    code=code,
                    reason=report.error or status,
                    status="aborted" if handler.status is TaskStatus.ABORTED else "failed",
                )
            )

    def _publish_start(self) -> None:
        context = self.context
        relations = context.relations
        base = relations.find("T_world_base")
        mount = context.plant.reflector_on if context.plant.reflector_on in ("c1", "c2") else "c2"
        try:
            flange_reflector = relations.flange_reflector(mount)
        except ControllerError:
            flange_reflector = None
        saved = [s for r in (base, flange_reflector) if r is not None for s in r.saved]
        calibration = ", ".join(f"{s.name} #{s.id}" for s in saved) or (
            "nominal" if base is not None else "unknown"
        )
        self.events.publish(
            RunStarted(
                t_s=self.events.now(),
                run_id=context.run_id,
                cell_id=self.cell.id,
                task_file=str(self.sequence.source),
                tasks=tuple(
                    RunTask(
                        id=context.task_id(i),
                        kind=t.type_name(),
                        subject=_subject(t),
                        summary=t.summary(),
                        sourceline=t.sourceline,
                    )
                    for i, t in enumerate(self.sequence.tasks)
                ),
                T_world_base=PoseModel.from_pose(base.pose if base else Pose.identity()),
                T_flange_reflector=(
                    PoseModel.from_pose(flange_reflector.pose) if flange_reflector else None
                ),
                calibration=calibration,
                simulated=context.simulation,
                first_task=self.first,
            )
        )

    # -- the end -----------------------------------------------------------------------
    def _finish(self, failed: TaskHandler[Any] | None) -> RunResult:
        store, context = self.store, self.context
        run_id = context.run_id
        if failed is None and self.watchdog.reason() is None:
            status, error = "completed", None
        elif failed is not None:
            status = "aborted" if failed.status is TaskStatus.ABORTED else "failed"
            error = f"{failed.task.label} ({self.sequence.where(failed.task)}): {failed.error}"
        else:
            status = "aborted" if self.watchdog.aborted else "failed"
            error = self.watchdog.reason()
        store.finish_run(run_id, status, error)  # type: ignore[arg-type]
        report = self._report(status, error)
        path = write_report(report, store.runs_dir)
        self.events.publish(
            RunFinished(
                t_s=self.events.now(),
                run_id=run_id,
                status=status,  # type: ignore[arg-type]
                reason=error or "",
                report=str(path),
            )
        )
        return RunResult(report, path, context)

    def _report(self, status: str, error: str | None) -> RunReport:
        store, context = self.store, self.context
        run = store.run(context.run_id)
        journal = {record.task_index: record for record in store.tasks(context.run_id)}
        tasks: list[TaskReport] = []
        for index, handler in enumerate(self.handlers):
            record = journal.get(index)
            if record is not None and index < self.first:
                tasks.append(_task_report(record))
            else:
                tasks.append(handler.report())
        finished = datetime.now(UTC)
        return RunReport(
            run_id=context.run_id,
            status=status,  # type: ignore[arg-type]
            task_file=str(self.sequence.source),
            task_sha256=self.sequence.sha256,
            cell_id=self.cell.id,
            simulation=context.simulation,
            started_at=run.started_at,
            finished_at=finished,
            duration_s=max(0.0, (finished - run.started_at).total_seconds()),
            tasks=tasks,
            calibrations=[CalibrationUsed.from_saved(s) for s in context.relations.used],
            error=error,
        )


def _task_report(record: TaskRecord) -> TaskReport:
    """A task's report as the journal holds it (also for the tasks of an earlier attempt)."""
    result = {k: v for k, v in record.result.items() if k in TaskReport.model_fields}
    duration = None
    if record.finished_at is not None:
        duration = max(0.0, (record.finished_at - record.started_at).total_seconds())
    fields: dict[str, Any] = {
        "index": record.task_index,
        "id": record.task_id,
        "type": record.type,
        "sourceline": record.sourceline,
        "status": record.status if record.status != "running" else "aborted",
        "started_at": record.started_at,
        "finished_at": record.finished_at,
        "duration_s": duration,
        "error": record.error,
    }
    for name in (
        "iterations",
        "residual",
        "truth_residual",
        "truth_loop_residual",
        "truth_hole_position_error_m",
    ):
        if name in result:
            fields[name] = result[name]
    fields["saved"] = result.get("saved", [])
    if fields["duration_s"] is not None and not math.isfinite(fields["duration_s"]):
        fields["duration_s"] = None
    return TaskReport.model_validate(fields)


def _subject(task: TaskModel) -> str | None:
    """What a task acts on, for viewers: a module, a probed fixture, a drill frame's hole."""
    for name in ("module", "target"):
        value = getattr(task, name, None)
        if isinstance(value, str):
            return value
    hole = getattr(task, "hole", None)
    return hole if isinstance(hole, str) else None


def _plant_after(sequence: TaskSequence, first: int) -> PlantState:
    """The plant state the tasks before ``first`` left, replayed from the task file."""
    plant = PlantState()
    for task in sequence.tasks[:first]:
        if isinstance(task, MessageTask):
            for action in task.simulate:
                if action.action == "mount-reflector":
                    plant.reflector_on = action.body
                elif action.action == "mount-tool":
                    plant.tool = action.tool or "drill"
                else:
                    plant.tool = "none"
        elif isinstance(task, DockTask):
            plant.docked = task.module
        elif isinstance(task, UnlockTask):
            plant.unlocked.add(task.module)
        elif isinstance(task, LockTask):
            plant.unlocked.discard(task.module)
        elif isinstance(task, UndockTask):
            plant.docked = None
    return plant
