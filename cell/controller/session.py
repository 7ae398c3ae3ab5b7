"""One ``cell execute``: check the inputs, reach the cell, run, record, report, exit status.

Nothing moves before every input is known good: the cell description, the task file
(schema, models, names, docking order, reach: `cell.taskxml`), a resumed run's task file
unchanged, an operator available for every message, and every task's handler set up on
this cell. Those problems exit 2, each as ``file:line: ...``. A run that ends failed or
aborted exits 1, as does a cell that cannot be reached; a completed run exits 0.

The run goes on a worker thread so that the main thread can take the operator's Ctrl-C
at once even while a command waits on a device: the first Ctrl-C stops the robot and
aborts the run, which then ends cleanly (journal, report); a second exits at once (the
journal is still consistent, each event being its own transaction).

Disks fill up (`cell.controller.disk`): a run starts only with room for its journal and
report (else it exits 1 before anything connects), a recording only with room for it, and
a recording that would take the journal's room is dropped with a warning while the run
goes on. The command never ends in a traceback: a defect prints one line and writes the
traceback to a file it names.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from rich.console import Console

from cell.bus import BusOptions
from cell.controller.clock import WallClock
from cell.controller.connection import ConnectedCell, ConnectError, connect_cell
from cell.controller.context import ControllerSettings
from cell.controller.disk import (
    RECORDING_MIN_FREE_BYTES,
    RUN_MIN_FREE_BYTES,
    RecordingGuard,
    free_bytes,
    megabytes,
)
from cell.controller.events import Events, EventSink
from cell.controller.executor import Executor, RunResult, SetupError
from cell.controller.handlers import bind_core_handlers
from cell.controller.progress import PausingOperator, Progress, terminal_console
from cell.controller.readiness import NotReady, readiness_problems
from cell.controller.recording import (
    RECORDING_NAME,
    RecordingOptions,
    finish_recording,
    serve_until_interrupted,
    start_recording,
)
from cell.controller.watchdog import Watchdog

if TYPE_CHECKING:
    from cell.celldesc import CellDescription
    from cell.dashboard.sinks import Sinks
    from cell.learning.feedforward import Feedforward
    from cell.operator import Operator
    from cell.store import Store
    from cell.tasks import TaskRegistry
    from cell.tasks.sequence import TaskSequence

EXIT_COMPLETED, EXIT_FAILED, EXIT_INVALID = 0, 1, 2

Connector = Callable[..., AbstractContextManager[ConnectedCell]]


@dataclass
class ExecuteOptions:
    file: Path
    cell_file: Path | None = None
    bus: BusOptions = field(default_factory=BusOptions)
    no_sim: bool = False
    yes: bool = False
    resume: str | None = None
    report: Path | None = None
    runs_dir: Path = Path("runs")
    seed: int | None = None
    sinks: Sinks | None = None
    no_recording: bool = False
    allow_nominal: bool = False
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    payload_model: Path | None = None
    """A trained payload-aware model (`cell.learning`): feed-forward before the tracker loop."""


class InvalidInput(Exception):  # noqa: N818 - a reason to exit 2, not an error of the code
    def __init__(self, lines: list[str]) -> None:
        super().__init__("\n".join(lines))
        self.lines = lines


def execute(
    options: ExecuteOptions,
    *,
    console: Console | None = None,
    connector: Connector | None = None,
) -> int:
    """Run ``cell execute`` and return its exit status.

    ``connector`` reaches the cell (default `connect_cell`); tests give an in-process one.
    A defect of this program prints one line (the traceback goes to a file) and exits 1.
    """
    try:
        return _execute(options, console, connector)
    except Exception as exc:  # a defect: one line for the operator, the traceback in a file
        _error(f"cell execute: internal error: {type(exc).__name__}: {exc}")
        _error(f"cell execute: this is a defect; its traceback is in {_save_traceback()}")
        return EXIT_FAILED


def _save_traceback() -> str:
    try:
        fd, path = tempfile.mkstemp(prefix="cell-execute-", suffix=".traceback.txt")
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            traceback.print_exc(file=out)
    except OSError as exc:
        return f"(nowhere: {exc})"
    return path


def _execute(options: ExecuteOptions, console: Console | None, connector: Connector | None) -> int:
    console = console or terminal_console()
    connector = connector or connect_cell
    from cell.store import DATABASE_NAME, Store, StoreError

    try:
        cell, recording = _inputs(options)
        feedforward = _feedforward(options.payload_model)
        existing = (options.runs_dir / DATABASE_NAME).exists()
        store = Store.open(options.runs_dir, create=False) if existing else None
    except (InvalidInput, StoreError) as exc:
        lines = exc.lines if isinstance(exc, InvalidInput) else [str(exc)]
        return _invalid([f"cell execute: {line}" for line in lines])
    free = free_bytes(options.runs_dir)
    if free < RUN_MIN_FREE_BYTES:
        if store is not None:
            store.close()
        _error(
            f"cell execute: {options.runs_dir}: {megabytes(free)} free on the disk that holds "
            f"it; a run needs {megabytes(RUN_MIN_FREE_BYTES)} for its journal and report: free "
            "some space, or pass --runs-dir on another disk"
        )
        _error(f"{options.file}: nothing was run")
        return EXIT_FAILED
    try:
        registry = bind_core_handlers(_registry())
        sequence = _sequence(options, cell, store, registry)
        operator = _operator(options, sequence, store)
        if store is None:
            store = Store.open(options.runs_dir)
    except InvalidInput as exc:
        if store is not None:
            store.close()
        return _invalid(exc.lines, options.file)
    except StoreError as exc:
        return _invalid([f"cell execute: {exc}"])
    with store:

        def say(text: str) -> None:
            console.print(text, markup=False, soft_wrap=True)

        where = ", ".join(options.bus.connect) or "the router of deploy/controller.json5"
        say(f"reaching cell {cell.id!r} at {where}")
        try:
            with connector(
                cell,
                bus=options.bus,
                no_sim=options.no_sim,
                seed=options.seed,
                runs_dir=options.runs_dir,
                say=say,
            ) as connected:
                return _run(
                    options,
                    cell,
                    store,
                    registry,
                    sequence,
                    operator,
                    connected,
                    recording,
                    console,
                    feedforward,
                )
        except ConnectError as exc:
            _error(f"cell execute: {exc}")
            return EXIT_FAILED
        except NotReady as exc:
            for problem in exc.problems:
                _error(f"cell execute: the cell is not ready: {problem}")
            _error(f"{options.file}: nothing was run")
            return EXIT_FAILED
        except InvalidInput as exc:
            return _invalid(exc.lines, options.file)


def _invalid(lines: list[str], file: Path | None = None) -> int:
    """Print every problem (and that nothing ran); the exit status of invalid input."""
    for line in lines:
        _error(line)
    if file is not None:
        _error(f"{file}: nothing was run")
    return EXIT_INVALID


def _inputs(options: ExecuteOptions) -> tuple[CellDescription, RecordingOptions]:
    from cell.celldesc import CellDescriptionError, load_cell

    try:
        if options.no_recording and options.sinks is not None and options.sinks.save is not None:
            raise ValueError("give --save PATH or --no-recording, not both")
        recording = RecordingOptions(options.sinks, off=options.no_recording)
        cell = load_cell(options.cell_file)
    except (ValueError, CellDescriptionError) as exc:
        raise InvalidInput([str(exc)]) from exc
    if not options.file.exists():
        raise InvalidInput([f"{options.file}: no such task file"])
    if options.report is not None:
        _check_writable(options.report)
    return cell, recording


def _feedforward(path: Path | None) -> Feedforward | None:
    """``--payload-model PATH``, read before anything moves."""
    if path is None:
        return None
    from cell.learning.feedforward import Feedforward
    from cell.learning.model import ModelFileError

    try:
        return Feedforward.load(path)
    except ModelFileError as exc:
        raise InvalidInput([f"--payload-model {exc}"]) from exc


def _check_writable(report: Path) -> None:
    """``--report PATH`` must be writable before anything moves, not after the run."""
    if report.is_dir():
        raise InvalidInput([f"--report {report}: is a folder; give a file path"])
    folder = next((p for p in (report.parent, *report.parent.parents) if p.exists()), Path("."))
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise InvalidInput([f"--report {report}: cannot write in {folder}; give a writable path"])
    if report.exists() and not os.access(report, os.W_OK):
        raise InvalidInput([f"--report {report}: the file is read-only; give another path"])


def _error(line: str) -> None:
    """One problem per line on stderr, never wrapped: tools read ``file:line: ...``."""
    print(line, file=sys.stderr, flush=True)


def _registry() -> TaskRegistry:
    from cell.tasks import TaskRegistry

    registry = TaskRegistry.default()
    for broken in registry.broken:
        _error(f"warning: {broken}")
    return registry


def _sequence(
    options: ExecuteOptions,
    cell: CellDescription,
    store: Store | None,
    registry: TaskRegistry,
) -> TaskSequence:
    from cell import taskxml
    from cell.reachability import default_inverse_kinematics
    from cell.store import StoreError
    from cell.tasks import Environment

    environment = Environment.for_cell(cell, store, default_inverse_kinematics(cell))
    result = taskxml.validate(options.file, environment=environment, registry=registry)
    for problem in result.warnings:
        _error(str(problem))
    if result.sequence is None:
        raise InvalidInput([str(p) for p in result.errors])
    sequence = result.sequence
    if options.resume is not None:
        if store is None:
            raise InvalidInput([f"{options.runs_dir}: no runs here to resume; pass --runs-dir"])
        try:
            record = store.find_run(options.resume)
        except StoreError as exc:
            raise InvalidInput([str(exc)]) from exc
        if record.status == "completed":
            raise InvalidInput([f"run {record.run_id} completed; there is nothing to resume"])
        if record.task_sha256 != sequence.sha256:
            raise InvalidInput(
                [
                    f"{options.file} is not the task file run {record.run_id} started with "
                    f"({record.task_file}, sha256 {record.task_sha256[:12]}…, now "
                    f"{sequence.sha256[:12]}…): it changed; start a new run instead"
                ]
            )
    return sequence


def _operator(options: ExecuteOptions, sequence: TaskSequence, store: Store | None) -> Operator:
    from cell.operator import AutoOperator, TerminalOperator
    from cell.tasks import MessageTask

    if options.yes:
        return AutoOperator()
    first = 0
    if options.resume is not None and store is not None:
        first = store.first_unfinished_task(store.find_run(options.resume).run_id) or 0
    messages = [t for t in sequence.tasks[first:] if isinstance(t, MessageTask)]
    if messages and not sys.stdin.isatty():
        where = sequence.where(messages[0])
        raise InvalidInput(
            [
                f"{where}: {messages[0].label} needs an operator's acknowledgement, but stdin "
                "is not a terminal: pass --yes to acknowledge every message automatically"
            ]
        )
    return TerminalOperator()


def _run(
    options: ExecuteOptions,
    cell: CellDescription,
    store: Store,
    registry: TaskRegistry,
    sequence: TaskSequence,
    operator: Operator,
    connected: ConnectedCell,
    recording: RecordingOptions,
    console: Console,
    feedforward: Feedforward | None = None,
) -> int:
    progress = Progress(console)
    executor = make_executor(
        sequence=sequence,
        cell=cell,
        store=store,
        registry=registry,
        operator=PausingOperator(operator, progress),
        connected=connected,
        sinks=[progress],
        settings=options.settings,
        feedforward=feedforward,
        allow_nominal=options.allow_nominal,
    )
    watchdog = executor.watchdog
    from cell.operator import TerminalOperator

    if isinstance(operator, TerminalOperator):  # Ctrl-C also ends a prompt that waits
        operator.interrupted = watchdog.interrupt.is_set
    problems = readiness_problems(connected.clients)
    if problems:
        raise NotReady(problems)
    try:
        executor.prepare(options.resume)
        if options.resume is not None and connected.started_here and executor.first > 0:
            for line in executor.rebuild_simulation():
                console.print(f"new simulated cell, done again: {line}", markup=False)
    except SetupError as exc:
        raise InvalidInput(str(exc).splitlines()) from exc
    _name_the_run(connected, executor.run_id)
    run_dir = store.run_dir(executor.run_id)
    saved_to = (recording.sinks.save if recording.sinks else None) or run_dir / RECORDING_NAME
    if recording.wanted() and not recording.off:
        free = free_bytes(saved_to)
        if free < RECORDING_MIN_FREE_BYTES:  # a live viewer may go on; nothing is saved
            recording = dataclasses.replace(recording, off=True)
            _error(
                f"warning: no recording: {megabytes(free)} free where it would go "
                f"({saved_to.parent}), less than the {megabytes(RECORDING_MIN_FREE_BYTES)} "
                "a recording needs; the run goes on without it"
            )
    if recording.wanted() and connected.endpoints:
        console.print("starting the recorder (cell dashboard) …", markup=False)
    recorder, lines = start_recording(
        recording,
        endpoints=connected.endpoints,
        cell_id=cell.id,
        run_dir=run_dir,
        run_id=executor.run_id,
        cell_file=options.cell_file,
        bus=connected.bus,
        keys=connected.keys,
    )
    for line in lines:
        console.print(line, markup=False, soft_wrap=True)
    guard = None
    if recorder is not None and not recording.off:
        guard = RecordingGuard(saved_to, recorder.process.kill, _error)
    try:
        with progress, _interruptible(watchdog, console):
            result = _in_worker(executor.run)
        progress.summary(result.report)
        if result.problem is not None:
            _error(f"cell execute: {result.problem}")
        if not result.report_written:
            _error(f"cell execute: no report at {result.report_path}; the summary above is all")
        else:
            console.print(f"report: {result.report_path}", markup=False, soft_wrap=True)
            if options.report is not None:
                _copy_report(result.report_path, options.report, console)
        if recording.serve:
            serve_until_interrupted(recorder, lambda text: console.print(text, markup=False))
    finally:
        if guard is not None:
            guard.close()
        if guard is None or guard.dropped is None:
            problem = finish_recording(recorder)
            if problem is not None:
                _error(f"warning: {problem}")
            with contextlib.suppress(OSError):
                os.chmod(saved_to, 0o640)
    if not result.report_written:
        return EXIT_FAILED
    return EXIT_COMPLETED if result.report.status == "completed" else EXIT_FAILED


def _name_the_run(connected: ConnectedCell, run_id: str) -> None:
    """The cell's lease says which run holds it, for a second controller's refusal."""
    from cell.clients import DeviceError

    clients = connected.clients
    holder = getattr(clients, "holder", None)
    if holder is not None:
        with contextlib.suppress(DeviceError):
            clients.robot.take_lease(holder, run_id)


def _copy_report(report_path: Path, copy: Path, console: Console) -> None:
    """``--report PATH``: the run and its own report stand if only the copy fails."""
    try:
        copy.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(report_path, copy)
    except OSError as exc:
        _error(f"--report {copy}: the copy failed: {exc}")
    else:
        console.print(f"report copied to {copy}", markup=False, soft_wrap=True)


def make_executor(
    *,
    sequence: TaskSequence,
    cell: CellDescription,
    store: Store,
    registry: TaskRegistry,
    operator: Operator,
    connected: ConnectedCell,
    sinks: list[EventSink],
    settings: ControllerSettings | None = None,
    feedforward: Feedforward | None = None,
    allow_nominal: bool = False,
) -> Executor:
    """An executor on a connected cell: its watchdog hears the clients' faults, its events
    go to ``sinks`` and to the bus."""
    clients = connected.clients
    watchdog = Watchdog(clients.robot.stop)
    clients.on_fault(watchdog.device_fault)
    events = Events(*sinks)
    if connected.events is not None:
        events.add(connected.events)
    return Executor(
        sequence=sequence,
        cell=cell,
        store=store,
        clients=clients,
        operator=operator,
        registry=registry,
        events=events,
        clock=connected.clock or WallClock(watchdog.interrupt),
        watchdog=watchdog,
        truth=connected.truth,
        settings=settings,
        feedforward=feedforward,
        allow_nominal=allow_nominal,
    )


def _in_worker(run: Callable[[], RunResult]) -> RunResult:
    """Run on a worker thread; the main thread stays free for the operator's Ctrl-C."""
    outcome: list[RunResult | BaseException] = []

    def target() -> None:
        try:
            outcome.append(run())
        except BaseException as exc:
            outcome.append(exc)

    worker = threading.Thread(target=target, name="cell run", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.2)
    result = outcome[0]
    if isinstance(result, BaseException):
        raise result
    return result


@contextmanager
def _interruptible(watchdog: Watchdog, console: Console) -> Iterator[None]:
    """First Ctrl-C: stop the robot and abort the run. Second: exit at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    presses = 0

    def on_interrupt(signum: int, frame: FrameType | None) -> None:
        nonlocal presses
        presses += 1
        if presses == 1:
            console.print(
                "Ctrl-C: stopping the robot and aborting the run (Ctrl-C again to exit now)",
                markup=False,
            )
            watchdog.abort("aborted by the operator (Ctrl-C)")
        else:
            os._exit(130)

    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
