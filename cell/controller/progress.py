"""The run on the terminal: the current task and its iterations live, a summary at the end.

It reads the controller events, as the dashboard does. On a terminal it redraws one
panel (rich ``Live``): every task with its state, and for a compensated task the last
iteration's ε_p and ε_r against a_p and a_r. Elsewhere (a pipe, a CI log) it prints one
line per event. Either way the run ends with a table of every task.
"""

from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rich import box
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from cell.protocol import (
    CompensationIteration,
    ControllerNote,
    DeviceFault,
    Message,
    RunFinished,
    RunStarted,
    RunTask,
    TaskFailed,
    TaskFinished,
    TaskStarted,
)

if TYPE_CHECKING:
    from collections.abc import Iterator

    from cell.operator import Acknowledgement, Operator
    from cell.report import Residual, RunReport

_MARK = {
    "pending": ("·", "dim"),
    "running": ("▶", "bold cyan"),
    "completed": ("✓", "green"),
    "failed": ("✗", "bold red"),
    "aborted": ("■", "yellow"),
    "not_run": ("·", "dim"),
}


@dataclass
class _Task:
    info: RunTask
    state: str = "pending"
    detail: str = ""


@dataclass
class _Run:
    run_id: str = ""
    tasks: list[_Task] = field(default_factory=list)
    current: int | None = None
    notes: list[str] = field(default_factory=list)
    """The controller's notes (a beam wait) since the run last moved on: shown until it does."""
    faults: list[str] = field(default_factory=list)
    """Faults since the current task started: shown until the next one starts."""


def terminal_console() -> Console:
    """stdout; 120 columns wide when it is not a terminal (a log keeps its tables whole)."""
    return Console(highlight=False, width=None if sys.stdout.isatty() else 120)


def _iteration_text(event: CompensationIteration) -> str:
    a_p = event.tolerance_position_m
    a_r = event.tolerance_rotation_rad
    p = f"ε_p {event.eps_p_m * 1e6:8.1f} µm" + (f" / {a_p * 1e6:.0f}" if a_p else "")
    r = f"ε_r {event.eps_r_rad * 1e6:7.0f} µrad" + (f" / {a_r * 1e6:.0f}" if a_r else "")
    return f"iteration {event.iteration}: {p}, {r} ({event.status.replace('_', ' ')})"


class Progress:
    """An event sink that shows the run. Use as a context manager around the run."""

    def __init__(self, console: Console | None = None, live: bool | None = None) -> None:
        self.console = console or terminal_console()
        self.live = self.console.is_terminal if live is None else live
        self._run = _Run()
        self._lock = threading.Lock()
        self._display: Live | None = None

    def __enter__(self) -> Progress:
        if self.live:
            self._display = Live(
                self._render(), console=self.console, refresh_per_second=4, transient=True
            )
            self._display.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._display is not None:
            self._display.stop()
            self._display = None

    @contextmanager
    def paused(self) -> Iterator[None]:
        """Stop redrawing while the operator is asked something on this terminal.

        The task list stays on the screen above the question: the live panel clears itself
        when it stops, so it is printed once, as it stands, before the question is asked.
        """
        display = self._display
        if display is not None:
            display.stop()
            with self._lock:
                snapshot = self._render()
            self.console.print(snapshot)
        try:
            yield
        finally:
            if display is not None:
                display.start()

    # -- the event sink ------------------------------------------------------------------
    def publish(self, event: Message) -> None:
        with self._lock:
            line = self._apply(event)
        if line is not None and not self.live:
            self.console.print(line, markup=False, soft_wrap=True)
        elif self._display is not None:
            self._display.update(self._render())

    def _label(self, index: int | None) -> str:
        if index is None or index >= len(self._run.tasks):
            return ""
        info = self._run.tasks[index].info
        name = f" {info.id!r}" if not info.id.startswith("#") else ""
        return f"[{index + 1}/{len(self._run.tasks)}] {info.kind}{name}"

    def _apply(self, event: Message) -> str | None:
        run = self._run
        if not isinstance(event, ControllerNote | DeviceFault):
            run.notes.clear()  # the run moved on: what a note said waiting for is over
        if isinstance(event, TaskStarted):
            run.faults.clear()
        if isinstance(event, RunStarted):
            run.run_id = event.run_id
            run.tasks = [_Task(info) for info in event.tasks]
            for done in run.tasks[: event.first_task]:
                done.state = "completed"
            mode = "simulated cell" if event.simulated else "cell"
            resumed = f", resuming at task {event.first_task + 1}" if event.first_task else ""
            return (
                f"run {event.run_id}: {len(event.tasks)} tasks on {mode} {event.cell_id!r}"
                f"{resumed}; calibration: {event.calibration}"
            )
        index = getattr(event, "task_index", None)
        task = run.tasks[index] if index is not None and index < len(run.tasks) else None
        if isinstance(event, TaskStarted) and task is not None:
            run.current, task.state = index, "running"
            return f"{self._label(index)} line {task.info.sourceline}: {task.info.summary}"
        if isinstance(event, CompensationIteration) and task is not None:
            task.detail = _iteration_text(event)
            return f"      {task.detail}"
        if isinstance(event, TaskFinished) and task is not None:
            task.state = "completed"
            task.detail = f"done in {event.duration_s:.1f} s" + (
                f", {event.iterations} iterations" if event.iterations is not None else ""
            )
            return f"{self._label(index)} completed in {event.duration_s:.1f} s"
        if isinstance(event, TaskFailed) and task is not None:
            task.state = event.status
            task.detail = event.reason
            return f"{self._label(index)} {event.status}: {event.reason}"
        if isinstance(event, DeviceFault):
            text = f"{event.device} {event.code}: {event.reason}"
            run.faults.append(text)
            return f"      fault: {text}"
        if isinstance(event, ControllerNote):
            run.notes.append(event.text)
            return f"      {event.text}"
        if isinstance(event, RunFinished):
            run.current = None
            return f"run {event.run_id} {event.status}" + (
                f": {event.reason}" if event.reason else ""
            )
        return None

    def _render(self) -> Group:
        run = self._run
        table = Table.grid(padding=(0, 1))
        for _ in range(4):
            table.add_column(no_wrap=True)
        table.add_column(no_wrap=True, overflow="ellipsis")
        for i, task in enumerate(run.tasks):
            mark, style = _MARK.get(task.state, ("?", ""))
            detail = task.detail if task.state != "pending" else task.info.summary
            table.add_row(
                Text(mark, style=style),
                Text(f"{i + 1:>2}"),
                Text(f"{task.info.kind:<9}", style=style),
                Text(task.info.id if not task.info.id.startswith("#") else ""),
                Text(detail, style="dim" if task.state == "pending" else ""),
            )
        header = Text(f"run {run.run_id}", style="bold")
        lines = [Text(line, style="yellow") for line in (run.faults + run.notes)[-3:]]
        return Group(header, table, *lines)

    # -- the end -------------------------------------------------------------------------
    def summary(self, report: RunReport) -> None:
        """The table of every task, printed once the run has ended; one line per task."""
        table = Table(
            title=f"run {report.run_id}: {report.status}",
            title_justify="left",
            box=box.SIMPLE_HEAD,
            pad_edge=False,
            collapse_padding=True,
        )
        numbers = ["s", "it", "εp", "εr", "U"]
        if report.simulation:
            numbers += ["true εp", "true εr"]
        table.add_column("#", justify="right", no_wrap=True, min_width=2)
        table.add_column("task", no_wrap=True, min_width=9)
        table.add_column("id", no_wrap=True, overflow="ellipsis", max_width=18)
        table.add_column("", no_wrap=True, min_width=1)
        for column in numbers:
            table.add_column(column, justify="right", no_wrap=True, min_width=len(column))
        table.caption = (
            "s: seconds; it: corrections; εp in µm, εr in µrad (the last measured; of a "
            "verify: the final state); U: U(P) of that measurement, µm (k = 2)"
        )
        table.caption_justify = "left"
        for task in report.tasks:
            mark, style = _MARK.get(task.status, ("?", ""))
            row: list[str | Text] = [
                str(task.index + 1),
                task.type,
                task.id or "",
                Text(mark, style=style),
                f"{task.duration_s:.1f}" if task.duration_s is not None else "",
                str(task.iterations) if task.iterations is not None else "",
                *_residual(task.residual),
                f"{task.uncertainty.position_m * 1e6:.0f}" if task.uncertainty else "",
            ]
            if report.simulation:
                truth: tuple[Text | str, Text | str] = _residual(task.truth_residual)
                if task.truth_hole_position_error_m is not None:
                    truth = (f"hole {task.truth_hole_position_error_m * 1e6:.0f}", "")
                if task.truth_verified is not None:
                    truth = _verified(task.truth_verified, task.tolerance)
                row += truth
            table.add_row(*row)
        self.console.print(table)
        failed = [t for t in report.tasks if t.status not in ("completed", "not_run")]
        for task in failed:
            mark, style = _MARK.get(task.status, ("?", ""))
            self.console.print(
                Text(f"{mark} {task.index + 1} line {task.sourceline}: {task.error}", style=style)
            )
        for relation in report.nominal_relations:
            self.console.print(
                Text(
                    f"nominal {relation.name} (calibrate it with {relation.calibrated_by}): "
                    f"{relation.source}",
                    style="yellow",
                )
            )
        for left in report.modules_left:
            style = "yellow" if left.locked else "bold red"
            self.console.print(Text(f"! {left.action}", style=style))
        if report.simulation:
            self.console.print(
                Text(
                    "true: simulation ground truth, never seen by the controller; "
                    "✗ a true figure out of the task's tolerance",
                    style="dim",
                )
            )


def _verified(truth: Residual, tolerance: Residual | None) -> tuple[Text | str, Text | str]:
    """The true figures of a verified final state, each marked ✗ beyond its tolerance."""
    p, r = _residual(truth)
    if tolerance is None:
        return p, r
    out_p = truth.position_m > tolerance.position_m
    out_r = tolerance.rotation_rad > 0.0 and truth.rotation_rad > tolerance.rotation_rad
    if tolerance.rotation_rad == 0.0:
        r = ""  # holes: a position only
    return (
        Text(f"{p} ✗", style="bold red") if out_p else p,
        Text(f"{r} ✗", style="bold red") if out_r else r,
    )


def _residual(residual: Residual | None) -> tuple[str, str]:
    if residual is None:
        return "", ""
    return f"{residual.position_m * 1e6:.1f}", f"{residual.rotation_rad * 1e6:.0f}"


class PausingOperator:
    """An operator whose questions pause the live display while they wait for an answer."""

    def __init__(self, operator: Operator, progress: Progress) -> None:
        self._operator = operator
        self._progress = progress

    def acknowledge(self, text: str, timeout_s: float | None = None) -> Acknowledgement:
        with self._progress.paused():
            return self._operator.acknowledge(text, timeout_s=timeout_s)
