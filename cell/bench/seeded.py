"""Seeded runs of task files on simulated cells in this process, in simulated time.

`cell bench adjust` and `cell bench drill` judge the product by what it makes: per seed a
new simulated cell (true robot, base, mounts, adapter, modules, frame, bushing, tracker
noise all drawn anew) and a fresh store, then ``tasks/calibrate.xml`` and the process file
(the hexapod, the drilling) run one after the other on that cell, as ``cell execute`` runs
them, refusing nominal relations. The cell is `devices.inproc` (no agents, no bus): waiting
steps the simulation, so a run takes a fraction of its simulated time and its figures do
not depend on the host's load; the seeds can run in parallel processes (``jobs``).

Each run keeps the reports and, per task, its simulated duration (from the cell's clock).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cell.celldesc import CellDescription
from cell.operator import Acknowledgement
from cell.protocol import Message, TaskFailed, TaskFinished, TaskStarted
from cell.report import RunReport
from cell.store import Store

TASKS = Path(__file__).resolve().parents[2] / "tasks"
CALIBRATE = TASKS / "calibrate.xml"

_SCRATCH = "/dev/shm" if Path("/dev/shm").is_dir() else None
"""Where each seed's store lives: in memory where the host has it, so that the journal's
fsync (synchronous FULL, as in a run) does not make a benchmark of the disk."""


@dataclass
class SeedRun:
    """One seed: the reports of its files in order (a refused or failed file ends it)."""

    seed: int
    reports: list[RunReport] = field(default_factory=list)
    refused: str | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    """CPU time of the process that ran it: what the run costs on a host shared with others."""
    cell_s: float = 0.0
    """The simulated cell's time at the end: how long the files took the cell."""
    sim_s: dict[tuple[int, int], float] = field(default_factory=dict)
    """(file index, task index) → simulated seconds the task took."""
    timings: dict[int, tuple[list[float], list[float]]] = field(default_factory=dict)
    """task index of the last file → the controller's (compute, total) s per iteration."""

    @property
    def status(self) -> str:
        if self.refused is not None:
            return "refused"
        if not self.reports:
            return "not run"
        failed = next((r for r in self.reports if r.status != "completed"), None)
        return "completed" if failed is None else f"{Path(failed.task_file).name} {failed.status}"

    @property
    def error(self) -> str | None:
        if self.refused is not None:
            return self.refused
        return next((r.error for r in self.reports if r.status != "completed"), None)

    @property
    def last(self) -> RunReport | None:
        return self.reports[-1] if self.reports else None


class _Quiet:
    """An operator who does every instruction at once, silently."""

    def acknowledge(self, text: str, timeout_s: float | None = None) -> Acknowledgement:
        return Acknowledgement(True, "auto")


class _Stopwatch:
    """Simulated start and end of each task, from the cell's own clock."""

    def __init__(self, now: Callable[[], float]) -> None:
        self.now = now
        self.started: dict[int, float] = {}
        self.took: dict[int, float] = {}

    def publish(self, event: Message) -> None:
        if not isinstance(event, TaskStarted | TaskFinished | TaskFailed):
            return
        index = event.task_index
        if index is None:  # not a task of the sequence: nothing to time
            return
        if isinstance(event, TaskStarted):
            self.started[index] = self.now()
        else:
            start = self.started.get(index)
            if start is not None:
                self.took[index] = self.now() - start


def run_seed(seed: int, cell: CellDescription, files: Sequence[Path]) -> SeedRun:
    """``files`` one after the other on one simulated cell of ``seed`` and a fresh store."""
    from cell import taskxml
    from cell.controller.executor import SetupError
    from cell.controller.handlers import bind_core_handlers
    from cell.controller.session import make_executor
    from cell.reachability import default_inverse_kinematics
    from cell.tasks import Environment, TaskRegistry
    from devices.inproc import connect_inproc

    run = SeedRun(seed)
    started, cpu = time.perf_counter(), time.process_time()
    with (
        tempfile.TemporaryDirectory(prefix="bench-", dir=_SCRATCH) as folder,
        Store.open(folder) as store,
        connect_inproc(cell, seed=seed) as connected,
    ):
        clock = connected.clock
        assert clock is not None
        for k, file in enumerate(files):
            registry = bind_core_handlers(TaskRegistry.default())
            environment = Environment.for_cell(cell, store, default_inverse_kinematics(cell))
            sequence = taskxml.load(file, environment=environment, registry=registry)
            stopwatch = _Stopwatch(clock.now)
            executor = make_executor(
                sequence=sequence,
                cell=cell,
                store=store,
                registry=registry,
                operator=_Quiet(),
                connected=connected,
                sinks=[stopwatch],
            )
            try:
                executor.prepare()
            except SetupError as exc:
                run.refused = f"{file.name}: {exc}"
                break
            result = executor.run()
            run.reports.append(result.report)
            run.sim_s.update({(k, i): s for i, s in stopwatch.took.items()})
            run.timings = {
                task.index: result.context.timings.of(task.index) for task in result.report.tasks
            }
            if result.report.status != "completed":
                break
        run.cell_s = clock.now()
    run.wall_s = time.perf_counter() - started
    run.cpu_s = time.process_time() - cpu
    return run


def _one(arguments: tuple[int, CellDescription, tuple[Path, ...]]) -> SeedRun:
    seed, cell, files = arguments
    return run_seed(seed, cell, files)


def run_seeds(
    seeds: Sequence[int],
    cell: CellDescription,
    files: Sequence[Path],
    *,
    jobs: int = 1,
    progress: Callable[[SeedRun], None] = lambda run: None,
) -> list[SeedRun]:
    """Every seed, in ``jobs`` processes; the runs in seed order."""
    work = [(seed, cell, tuple(files)) for seed in seeds]
    runs: list[SeedRun] = []
    if jobs <= 1:
        for item in work:
            runs.append(_one(item))
            progress(runs[-1])
        return runs
    with multiprocessing.get_context("fork").Pool(jobs) as pool:
        for run in pool.imap(_one, work):
            runs.append(run)
            progress(run)
    return runs


def stats(values: Sequence[float]) -> tuple[float, float, float]:
    """p50, p95 and max; NaN for none."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.max())


def tasks_of(report: RunReport | None, kind: str) -> Iterator[Any]:
    if report is None:
        return iter(())
    return (t for t in report.tasks if t.type == kind)


def header(what: str, runs: Sequence[SeedRun], jobs: int, wall_s: float) -> list[str]:
    """What was run, where, and how long it took; what 100 runs take at that rate, and on
    ``jobs`` otherwise idle cores (the CPU time: on a shared host the wall time is not)."""
    seeds = [r.seed for r in runs]
    per_run = wall_s / max(len(runs), 1)
    cpu = sum(r.cpu_s for r in runs) / max(len(runs), 1)
    cell_s = sum(r.cell_s for r in runs) / max(len(runs), 1)
    return [
        f"{what}: {len(runs)} seeded simulated cells (seeds {min(seeds)}-{max(seeds)}), "
        "in this process, in simulated time (devices.inproc: no agents, no bus), "
        f"{jobs} job(s) in parallel",
        f"wall time {wall_s:.0f} s ({per_run:.1f} s a seed: 100 seeds about "
        f"{per_run * 100 / 60:.0f} min on this host now); CPU {cpu:.1f} s a seed: 100 seeds "
        f"about {cpu * 100 / jobs / 60:.0f} min on {jobs} idle core(s), for "
        f"{cell_s:.0f} s of the cell's time a seed; load average {_load()}",
    ]


def _load() -> str:
    """The host's 1, 5 and 15 min load averages: the wall time depends on what else runs."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def print_report(
    runs: Sequence[SeedRun],
    jobs: int,
    wall_s: float,
    console: Any,
    *,
    what: str,
    title: str,
    rows: Sequence[tuple[str, str, tuple[float, float, float]]],
    verdict: Sequence[str],
) -> None:
    """A seeded bench's header, its table of (quantity, unit, p50/p95/max), its verdict lines
    and every seed that did not complete (`cell.bench.adjust`, `cell.bench.drill`)."""
    from rich.table import Table

    for line in header(what, runs, jobs, wall_s):
        console.print(line, markup=False, soft_wrap=True)
    table = Table(title=title, title_justify="left")
    for column in ("quantity", "unit", "p50", "p95", "max"):
        table.add_column(column, justify="left" if column == "quantity" else "right")
    for name, unit, (p50, p95, worst) in rows:
        table.add_row(name, unit, f"{p50:.3g}", f"{p95:.3g}", f"{worst:.3g}")
    console.print(table)
    for line in verdict:
        console.print(line, markup=False, soft_wrap=True)
    for run in runs:
        if run.status != "completed":
            console.print(
                f"  seed {run.seed}: {run.status}: {run.error}", markup=False, soft_wrap=True
            )
    console.print(
        "true: simulation ground truth, never seen by the controller", markup=False, style="dim"
    )
