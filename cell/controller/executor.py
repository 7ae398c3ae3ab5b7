"""Runs a task sequence on a cell: journal, events, watchdog, one handler per task, the report.

The run is journalled as it happens (`cell.store`): the run's start, each task's start and
end with what it measured, every compensation iteration and every device fault, each
committed before the run goes on, so that after a ``kill -9`` the journal is consistent
up to the last event. A run stops at the first task that does not complete; the tasks
after it are reported ``not_run``. ``resume`` continues a run at its first unfinished task
(`Store.resume_run` refuses a task file that changed) and reports the earlier tasks from
the journal. Every run ends with ``runs/<run-id>/report.json``, written atomically.

A journal that cannot be written (the disk filled up, `cell.store.StoreFullError`) ends the
run: the robot is stopped, the task fails saying so, the run's end is journalled if the
store's reserve allows and its report written, and ``run_finished`` is published whatever
the disk; `RunResult.problem` says what could not be kept.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, cast

from cell.clients import DeviceError
from cell.controller.chain import CALIBRATED_BY, Need, Relations
from cell.controller.context import ControllerContext, ControllerSettings, PlantState
from cell.controller.errors import ControllerError
from cell.controller.events import Events
from cell.controller.handlers.base import ControllerHandler
from cell.controller.handlers.rest import end_rest
from cell.controller.safe_end import (
    modules_left,
    restore_unlocked_modules,
    secure_unlocked_modules,
)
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
from cell.report import (
    CalibrationUsed,
    ModuleLeft,
    NominalRelation,
    RunReport,
    RunStatus,
    TaskReport,
    write_report,
)
from cell.store import RunState, StoreError, new_run_id
from cell.tasks import TaskHandler, TaskRegistry, TaskStatus
from cell.tasks.core import DockTask, LockTask, MessageTask, UndockTask, UnlockTask
from cell.tasks.model import TaskModel
from cell.tasks.sequence import TaskSequence

if TYPE_CHECKING:
    from cell.celldesc import CellDescription
    from cell.clients import CellClients
    from cell.controller.clock import Clock
    from cell.learning.feedforward import Feedforward
    from cell.operator import Operator
    from cell.simtruth import TruthMonitor
    from cell.store import Store, TaskRecord


log = logging.getLogger(__name__)

T = TypeVar("T")


class SetupError(ControllerError):
    """A task cannot run on this cell as described; found before anything moves."""

    code = "setup"


class NominalRefusedError(SetupError):
    """The run would use a relation nominal that a calibration task measures."""

    code = "nominal"


CALIBRATION_FILE = "tasks/calibrate.xml"
"""The shipped task file that runs every calibration, named in the refusal."""


@dataclass
class RunResult:
    report: RunReport
    report_path: Path
    context: ControllerContext
    problem: str | None = None
    """What of the run's record could not be kept (a full disk), or None."""
    report_written: bool = True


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
        feedforward: Feedforward | None = None,
        allow_nominal: bool = False,
    ) -> None:
        self.sequence = sequence
        self.allow_nominal = allow_nominal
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
            feedforward=feedforward,
        )
        self.handlers: list[TaskHandler[Any]] = []
        self.current: int | None = None
        self.first = 0
        self.resumed: str | None = None
        self._new_run_id: str | None = None
        self.journal_error: str | None = None
        self._started_at = datetime.now(UTC)
        self._left: list[ModuleLeft] = []
        watchdog.on_fault(self._outside_fault)
        store.on_full = self._disk_full

    def _disk_full(self) -> None:
        """The store spent its reserve: stop now, while the rest still holds the run's end."""
        if self.journal_error is None:
            self.journal_error = (
                f"the disk holding {self.store.runs_dir} is full: the run stops, so that its "
                "journal and report still fit"
            )
            log.error("%s", self.journal_error)
            self.watchdog.abort(self.journal_error)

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
        with self.context.relations.quiet():  # checks, not uses
            for index, task in enumerate(self.sequence.tasks):
                handler = self.registry.handler_for(task, index)
                if index >= self.first:
                    try:
                        handler.setup(self.context)
                    except (ControllerError, ValueError) as exc:
                        where = self.sequence.where(task)
                        raise SetupError(f"{where}: {task.label}: {exc}") from exc
                self.handlers.append(handler)
        if not self.allow_nominal:
            self._refuse_nominal()
        if self.resumed is not None and self.context.plant.unlocked:
            try:
                restore_unlocked_modules(self.context)
            except DeviceError as exc:
                raise SetupError(
                    f"cannot resume: {', '.join(sorted(self.context.plant.unlocked))} must be "
                    f"unlocked for the tasks left, and could not be ({exc})"
                ) from exc

    def _refuse_nominal(self) -> None:
        """Refuse a run whose tasks would rest on a relation no calibration measured.

        A relation counts as calibrated when the store holds a calibration of it that fits
        the task (the reflector's mount, the hole's depth) or an earlier task of this
        sequence calibrates it.
        """
        relations, problems = self.context.relations, []
        calibrated_here: list[Need] = []
        reported: set[str] = set()  # one line per relation, at its first use
        for index in range(self.first, len(self.sequence.tasks)):
            handler = self.handlers[index]
            if not isinstance(handler, ControllerHandler):
                continue
            task = handler.task
            plant = _plant_after(self.sequence, index)
            for need in handler.needs(plant):
                if any(_serves(done, need) for done in calibrated_here):
                    continue
                why = relations.missing(need)
                if why is None or need.name in reported:
                    continue
                reported.add(need.name)
                problems.append(
                    f"{self.sequence.where(task)}: {task.label} would use {need.name} "
                    f"nominal ({why}): calibrate it first with <{CALIBRATED_BY[need.name]}> "
                    f"({CALIBRATION_FILE} runs every calibration), or pass --allow-nominal"
                )
            calibrated_here += handler.calibrates(plant)
        if problems:
            raise NominalRefusedError("\n".join(problems))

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
        self._started_at = datetime.now(UTC)
        context.run_id = self.run_id
        if self.resumed is not None:
            first = self._journal(lambda: store.resume_run(self.run_id, sequence.sha256))
            self.first = self.first if first is None else first
        else:
            self._journal(
                lambda: store.start_run(
                    sequence.source,
                    sequence.sha256,
                    cell_id=self.cell.id,
                    simulation=context.simulation,
                    task_count=len(sequence.tasks),
                    run_id=self.run_id,
                )
            )
        self._publish_start()
        failed: TaskHandler[Any] | None = None
        for index in range(self.first, len(sequence.tasks)):
            handler = self.handlers[index]
            if failed is not None or (self.journal_error is not None and index > self.first):
                break
            self.current = index
            self._run_task(handler)
            if handler.status is not TaskStatus.COMPLETED:
                failed = handler
        self.current = None
        self._secure(failed)
        return self._finish(failed)

    def _journal(self, write: Callable[[], T]) -> T | None:
        """A journal write; when the disk refuses it, the run stops (the robot first)."""
        try:
            return write()
        except StoreError as exc:
            if self.journal_error is None:
                self.journal_error = f"the journal could not be written: {exc}"
                log.error("%s", self.journal_error)
                self.watchdog.abort(self.journal_error)
            return None

    def _secure(self, failed: TaskHandler[Any] | None) -> None:
        """After a stop, lock a module left unlocked where it stands; note what is left."""
        plant = self.context.plant
        before = set(plant.unlocked)
        problems: dict[str, DeviceError] = {}
        if before and (failed is not None or self.watchdog.reason() is not None):
            problems = secure_unlocked_modules(self.context)
        self._end_rest("the run ended before its lock")
        self._left = modules_left(self.context, problems, before - plant.unlocked)

    def _end_rest(self, why: str) -> None:
        """SoftDeact for a module an adjust left at rest (best effort: a robot that cannot
        be told is stopped by its own controller, and the note says so)."""
        if self.context.plant.resting is None:
            return
        try:
            end_rest(self.context, why)
        except DeviceError as exc:
            self.context.note(f"could not end the soft servo: {exc}", None, level="warning")

    def _should_stop(self) -> str | None:
        return self.watchdog.reason() if self.watchdog.aborted else None

    def _run_task(self, handler: TaskHandler[Any]) -> None:
        context, task, index = self.context, handler.task, handler.index
        resting = context.plant.resting
        locks_it = isinstance(task, LockTask) and task.module == resting
        if resting is not None and not locks_it and not isinstance(task, MessageTask):
            self._end_rest(f"is wound up again: {task.label} came before its lock")
        task_id = context.task_id(index)
        self._journal(
            lambda: self.store.start_task(
                context.run_id,
                index,
                type=task.type_name(),
                task_id=task.id,
                sourceline=task.sourceline,
            )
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
        status = cast("RunState", handler.status.value)  # the handler has finished
        code = getattr(handler, "error_code", None) or (
            "aborted" if handler.status is TaskStatus.ABORTED else "failed"
        )
        if code == "journal" and self.journal_error is None:  # a handler's write failed
            self.journal_error = report.error or "the journal could not be written"
            self.watchdog.abort(self.journal_error)
        result = report.model_dump(mode="json", exclude_none=True) | {"error_code": code}
        self._journal(
            lambda: self.store.finish_task(
                context.run_id,
                index,
                status,
                error=report.error,
                result=result,
            )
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
        mount = context.plant.reflector_on if context.plant.reflector_on in ("c1", "c2") else "c2"
        with relations.quiet():  # what is known at the start, not a use
            base = relations.find("T_world_base")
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
                task_file=Path(self.sequence.source).name,  # no host paths on the bus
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
        status: RunStatus
        if failed is None and self.watchdog.reason() is None and self.journal_error is None:
            status, error = "completed", None
        elif failed is not None:
            status = "aborted" if failed.status is TaskStatus.ABORTED else "failed"
            error = f"{failed.task.label} ({self.sequence.where(failed.task)}): {failed.error}"
        else:
            status = "aborted" if self.watchdog.aborted else "failed"
            error = self.watchdog.reason() or self.journal_error
        if self.journal_error is not None:
            status = "failed"
        self._journal(lambda: store.finish_run(run_id, status, error))
        report = self._report(status, error)
        path, problem = self._write_report(report)
        self.events.publish(
            RunFinished(
                t_s=self.events.now(),
                run_id=run_id,
                status=status,
                reason=error or "",
                report=f"{run_id}/report.json",  # relative to the runs folder: no host paths
            )
        )
        problem = "; ".join(p for p in (self.journal_error, problem) if p) or None
        return RunResult(report, path, context, problem, report_written=path.exists())

    def _write_report(self, report: RunReport) -> tuple[Path, str | None]:
        """Write the report; on a full disk spend the store's reserve and try again."""
        from cell.report import report_path

        for attempt in range(2):
            try:
                return write_report(report, self.store.runs_dir), None
            except OSError as exc:
                if attempt == 0 and self.store.release_reserve():
                    continue
                problem = f"the report could not be written: {exc}"
                log.error("%s", problem)
                return report_path(self.store.runs_dir, report.run_id), problem
        raise AssertionError("unreachable")

    def _report(self, status: RunStatus, error: str | None) -> RunReport:
        store, context = self.store, self.context
        try:
            started_at = store.run(context.run_id).started_at
            journal = {record.task_index: record for record in store.tasks(context.run_id)}
        except StoreError:  # the run's start never reached the journal
            started_at, journal = self._started_at, {}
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
            status=status,
            task_file=str(self.sequence.source),
            task_sha256=self.sequence.sha256,
            cell_id=self.cell.id,
            simulation=context.simulation,
            started_at=started_at,
            finished_at=finished,
            duration_s=max(0.0, (finished - started_at).total_seconds()),
            tasks=tasks,
            calibrations=[CalibrationUsed.from_saved(s) for s in context.relations.used],
            nominal_relations=[
                NominalRelation(
                    name=r.name, source=r.source, calibrated_by=CALIBRATED_BY.get(r.name, "")
                )
                for r in context.relations.nominal
            ],
            allow_nominal=self.allow_nominal,
            modules_left=self._left,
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
        "uncertainty",
        "decision_rule",
        "truth_residual",
        "truth_loop_residual",
        "truth_hole_position_error_m",
        "tolerance",
        "truth_verified",
        "verified",
        "uncertainty_k2",
        "realtime",
        "truth_ballbar",
    ):
        if name in result:
            fields[name] = result[name]
    fields["saved"] = result.get("saved", [])
    if fields["duration_s"] is not None and not math.isfinite(fields["duration_s"]):
        fields["duration_s"] = None
    return TaskReport.model_validate(fields)


def _serves(done: Need, need: Need) -> bool:
    """Whether a calibration of ``done`` earlier in the sequence serves ``need``."""
    if done.name != need.name:
        return False
    for value, wanted in ((done.mount, need.mount), (done.frame, need.frame)):
        if wanted is not None and value is not None and value != wanted:
            return False
    if need.depth_m is not None and done.depth_m is not None:
        return abs(done.depth_m - need.depth_m) <= 1e-5
    return True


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
