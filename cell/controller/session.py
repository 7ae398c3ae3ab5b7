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
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import threading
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
from cell.controller.events import Events, EventSink
from cell.controller.executor import Executor, RunResult, SetupError
from cell.controller.handlers import bind_core_handlers
from cell.controller.progress import PausingOperator, Progress, terminal_console
from cell.controller.recording import RecordingOptions, finish_recording, start_recording
from cell.controller.watchdog import Watchdog

if TYPE_CHECKING:
    from cell.celldesc import CellDescription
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
    rerun: str | None = None
    no_recording: bool = False
    settings: ControllerSettings = field(default_factory=ControllerSettings)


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
    """
    console = console or terminal_console()
    connector = connector or connect_cell
    from cell.store import DATABASE_NAME, Store, StoreError

    try:
        cell, recording = _inputs(options)
        existing = (options.runs_dir / DATABASE_NAME).exists()
        store = Store.open(options.runs_dir, create=False) if existing else None
    except (InvalidInput, StoreError) as exc:
        lines = exc.lines if isinstance(exc, InvalidInput) else [str(exc)]
        return _invalid([f"cell execute: {line}" for line in lines])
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
                )
        except ConnectError as exc:
            _error(f"cell execute: {exc}")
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
        recording = RecordingOptions.parse(options.rerun, options.no_recording)
        cell = load_cell(options.cell_file)
    except (ValueError, CellDescriptionError) as exc:
        raise InvalidInput([str(exc)]) from exc
    if not options.file.exists():
        raise InvalidInput([f"{options.file}: no such task file"])
    if options.report is not None:
        _check_writable(options.report)
    return cell, recording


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


def _operator(options: ExecuteOptions, sequence: TaskSequence, store: Store | None) -> object:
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
    operator: object,
    connected: ConnectedCell,
    recording: RecordingOptions,
    console: Console,
) -> int:
    progress = Progress(console)
    executor = make_executor(
        sequence=sequence,
        cell=cell,
        store=store,
        registry=registry,
        operator=PausingOperator(operator, progress),  # type: ignore[arg-type]
        connected=connected,
        sinks=[progress],
        settings=options.settings,
    )
    watchdog = executor.watchdog
    from cell.operator import TerminalOperator

    if isinstance(operator, TerminalOperator):  # Ctrl-C also ends a prompt that waits
        operator.interrupted = watchdog.interrupt.is_set
    try:
        executor.prepare(options.resume)
        if options.resume is not None and connected.started_here and executor.first > 0:
            for line in executor.rebuild_simulation():
                console.print(f"new simulated cell, done again: {line}", markup=False)
    except SetupError as exc:
        raise InvalidInput([str(exc)]) from exc
    run_dir = store.run_dir(executor.run_id)
    recorder, line = start_recording(
        recording,
        endpoints=connected.endpoints,
        cell_id=cell.id,
        run_dir=run_dir,
        run_id=executor.run_id,
        cell_file=options.cell_file,
        bus=connected.bus,
        keys=connected.keys,
    )
    console.print(line, markup=False, soft_wrap=True)
    try:
        with progress, _interruptible(watchdog, console):
            result = _in_worker(executor.run)
    finally:
        problem = finish_recording(recorder)
        if problem is not None:
            _error(f"warning: {problem}")
    progress.summary(result.report)
    console.print(f"report: {result.report_path}", markup=False, soft_wrap=True)
    if options.report is not None:
        try:
            options.report.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(result.report_path, options.report)
        except OSError as exc:  # the run and its own report stand; only the copy failed
            _error(f"--report {options.report}: the copy failed: {exc}")
        else:
            console.print(f"report copied to {options.report}", markup=False, soft_wrap=True)
    return EXIT_COMPLETED if result.report.status == "completed" else EXIT_FAILED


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
