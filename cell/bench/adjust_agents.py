"""``cell bench adjust --agents``: the hexapod adjustment on the simulated cell's agents.

The controller's own cost per iteration, with and without the dashboard recording
(``--dashboard``), measured on agent processes in wall-clock time. It runs
``tasks/hexapod.xml`` with ``--allow-nominal`` on a fresh store (what it measures is the
controller, not the accuracy: `cell.bench.adjust` runs calibrate, then the hexapod, and
judges the final state by the simulation's truth) and reads the adjust's figures whatever
the run's verification says.

Each run is a new simulated cell (a new seed: new true robot, base, mounts, module, tracker
noise) and a fresh store, so no calibration carries over; the controller runs
``tasks/hexapod.xml`` (probe, dock, unlock, adjust, lock, undock) as ``cell execute`` does,
and the adjust is measured:

- corrections commanded after the approach (the thesis: a few, within 10 s);
- the adjust's wall time, approach included;
- the last measured ε_p and ε_r (the loop's own view, within a_p and a_r when it converged);
- the true ε_p and ε_r of the module's capto (simulation ground truth, which the controller
  never sees);
- the true ε_p and ε_r of the point the loop steered: the true reflector through the
  controller's own T_reflector_P. That is what the tracker and the loop leave, without the
  errors of the relations the chain assumes (the adapter, eq. 6.19 at docking), and is held
  against the tracker's own uncertainty at that range;
- the controller's own time per iteration: frames and law (compute), and that plus the
  journal's commit and the event's publication (total); no motion, settling or window.

The simulated cell's ``reset`` command gives each run its seed without restarting the
processes when the agents offer it; otherwise the cell is started anew for each run.
``--dashboard`` runs every seed twice, without and with the dashboard's recorder
subscribed, and prints the ratio (the recorder's cost to the controller).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from cell.bus import BusOptions
from cell.celldesc import CellDescription, load_cell
from cell.controller.connection import ConnectedCell, connect_cell
from cell.controller.handlers import bind_core_handlers
from cell.controller.progress import terminal_console
from cell.controller.session import Connector, make_executor
from cell.operator import AutoOperator
from cell.store import Store
from cell.tasks import TaskRegistry

TRACKER_POSITION_2SIGMA_M = 40e-6
"""LTD800 at 4 m: ±10 ppm 2σ per coordinate is ±40 µm (thesis 5.2, table 5.5)."""
TRACKER_ROTATION_2SIGMA_RAD = math.radians(0.02)
"""LTD800 orientation, ±0.02° 2σ (table 5.5); at the lever to P it adds to the position."""

DEFAULT_TASK_FILE = Path(__file__).resolve().parents[2] / "tasks" / "hexapod.xml"


@dataclass
class AdjustRun:
    seed: int
    status: str
    error: str | None = None
    corrections: int | None = None
    wall_s: float | None = None
    eps_p_m: float | None = None
    eps_r_rad: float | None = None
    true_p_m: float | None = None
    true_r_rad: float | None = None
    loop_p_m: float | None = None
    loop_r_rad: float | None = None
    lever_m: float | None = None
    compute_s: list[float] = field(default_factory=list)
    total_s: list[float] = field(default_factory=list)


@dataclass
class Series:
    name: str
    runs: list[AdjustRun]


def _sequence(task_file: Path, cell: CellDescription, store: Store, registry: TaskRegistry) -> Any:
    from cell import taskxml
    from cell.reachability import default_inverse_kinematics
    from cell.tasks import Environment

    environment = Environment.for_cell(cell, store, default_inverse_kinematics(cell))
    return taskxml.load(task_file, environment=environment, registry=registry)


def one_run(
    connected: ConnectedCell, cell: CellDescription, task_file: Path, seed: int
) -> AdjustRun:
    """Run the task file once on a connected cell with a fresh store; measure its adjust."""
    registry = bind_core_handlers(TaskRegistry.default())
    with tempfile.TemporaryDirectory(prefix="bench-adjust-") as folder, Store.open(folder) as store:
        sequence = _sequence(task_file, cell, store, registry)
        executor = make_executor(
            sequence=sequence,
            cell=cell,
            store=store,
            registry=registry,
            operator=_QuietOperator(),
            connected=connected,
            sinks=[],
            allow_nominal=True,
        )
        executor.prepare()
        result = executor.run()
        report = result.report
        adjusts = [t for t in report.tasks if t.type == "adjust"]
        if not adjusts:
            return AdjustRun(seed=seed, status=report.status, error=report.error)
        adjust = adjusts[0]
        run = AdjustRun(seed=seed, status=adjust.status, error=adjust.error)
        run.corrections = adjust.iterations
        run.wall_s = adjust.duration_s
        if adjust.residual is not None:
            run.eps_p_m, run.eps_r_rad = adjust.residual.position_m, adjust.residual.rotation_rad
        if adjust.truth_residual is not None:
            run.true_p_m = adjust.truth_residual.position_m
            run.true_r_rad = adjust.truth_residual.rotation_rad
        if adjust.truth_loop_residual is not None:
            run.loop_p_m = adjust.truth_loop_residual.position_m
            run.loop_r_rad = adjust.truth_loop_residual.rotation_rad
        chain = result.context.relations.chain("capto", "c2")
        run.lever_m = float(np.linalg.norm(chain.T_reflector_P.position))
        run.compute_s, run.total_s = result.context.timings.of(adjust.index)
        return run


class _QuietOperator(AutoOperator):
    def acknowledge(self, text: str, timeout_s: float | None = None) -> Any:
        from cell.operator import Acknowledgement

        return Acknowledgement(True, "auto")


@contextmanager
def _recorder(connected: ConnectedCell, cell: CellDescription, folder: Path) -> Iterator[None]:
    from cell.dashboard import Sinks, start_recorder

    recorder = start_recorder(connected.endpoints, cell.id, Sinks(save=folder / "bench.rrd"))
    recorder.wait_ready(15.0, bus=connected.bus)
    try:
        yield
    finally:
        recorder.finish(30.0)


def run_bench(
    *,
    runs: int,
    seed0: int,
    cell: CellDescription,
    task_file: Path,
    bus: BusOptions | None,
    dashboard: bool,
    connector: Connector | None = None,
    progress: Callable[[str], None] = print,
) -> list[Series]:
    """Every run, in series: without, and with ``dashboard``, the dashboard recording."""
    connector = connector or connect_cell
    modes = [False, True] if dashboard else [False]
    series = [Series("dashboard recording" if m else "no dashboard", []) for m in modes]
    with tempfile.TemporaryDirectory(prefix="bench-adjust-") as scratch, ExitStack() as stack:
        folder = Path(scratch)

        def open_cell(seed: int) -> AbstractContextManager[ConnectedCell]:
            return connector(
                cell, bus=bus or BusOptions(), no_sim=False, seed=seed, runs_dir=folder, say=_silent
            )

        shared = stack.enter_context(open_cell(seed0))
        reset = getattr(shared.clients.sim, "reset", None)
        for k in range(runs):
            seed = seed0 + k
            for recording, target in zip(modes, series, strict=True):
                with ExitStack() as run_stack:
                    if reset is not None:
                        reset(seed)
                        connected = shared
                    elif k == 0 and not recording:
                        connected = shared
                    else:  # no reset: the simulated cell is started anew with the seed
                        connected = run_stack.enter_context(open_cell(seed))
                    if recording:
                        run_stack.enter_context(_recorder(connected, cell, folder))
                    run = one_run(connected, cell, task_file, seed)
                target.runs.append(run)
                progress(_line(k, runs, target.name, run))
    return series


def _silent(_: str) -> None:
    return None


def _line(k: int, runs: int, name: str, run: AdjustRun) -> str:
    if run.status != "completed":
        return f"run {k + 1}/{runs} (seed {run.seed}, {name}): {run.status}: {run.error}"
    return (
        f"run {k + 1}/{runs} (seed {run.seed}, {name}): {run.corrections} corrections, "
        f"{run.wall_s:.1f} s, ε_p {run.eps_p_m * 1e6:.1f} µm, true ε_p {run.true_p_m * 1e6:.1f} µm"
        if run.true_p_m is not None and run.eps_p_m is not None and run.wall_s is not None
        else f"run {k + 1}/{runs} (seed {run.seed}, {name}): completed"
    )


def _stats(values: list[float]) -> tuple[float, float, float]:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.max())


def rows(series: Series) -> list[tuple[str, str, tuple[float, float, float]]]:
    """(quantity, unit, (p50, p95, max)) of one series' completed runs."""
    done = [r for r in series.runs if r.status == "completed"]

    def of(name: str, scale: float = 1.0) -> list[float]:
        return [getattr(r, name) * scale for r in done if getattr(r, name) is not None]

    compute = [c * 1e3 for r in done for c in r.compute_s]
    total = [t * 1e3 for r in done for t in r.total_s]
    return [
        ("corrections after the approach", "", _stats(of("corrections"))),
        ("adjust wall time", "s", _stats(of("wall_s"))),
        ("measured ε_p", "µm", _stats(of("eps_p_m", 1e6))),
        ("measured ε_r", "µrad", _stats(of("eps_r_rad", 1e6))),
        ("true ε_p (simulation truth)", "µm", _stats(of("true_p_m", 1e6))),
        ("true ε_r (simulation truth)", "µrad", _stats(of("true_r_rad", 1e6))),
        ("true ε_p of the steered point", "µm", _stats(of("loop_p_m", 1e6))),
        ("true ε_r of the steered point", "µrad", _stats(of("loop_r_rad", 1e6))),
        ("controller / iteration: frames + law", "ms", _stats(compute)),
        ("controller / iteration: + journal + event", "ms", _stats(total)),
    ]


def print_tables(series: list[Series], console: Console | None = None) -> None:
    console = console or terminal_console()
    for one in series:
        done = [r for r in one.runs if r.status == "completed"]
        table = Table(
            title=f"adjust of hexapod-1, {len(one.runs)} seeded cells, {one.name}: "
            f"{len(done)} completed",
            title_justify="left",
        )
        for column in ("quantity", "unit", "p50", "p95", "max"):
            table.add_column(column, justify="left" if column == "quantity" else "right")
        for name, unit, (p50, p95, worst) in rows(one):
            table.add_row(name, unit, f"{p50:.3g}", f"{p95:.3g}", f"{worst:.3g}")
        console.print(table)
        for run in one.runs:
            if run.status != "completed":
                console.print(f"  seed {run.seed}: {run.status}: {run.error}", markup=False)
    levers = [r.lever_m for s in series for r in s.runs if r.lever_m is not None]
    if levers:
        lever = float(np.median(levers))
        bound_p = TRACKER_POSITION_2SIGMA_M + TRACKER_ROTATION_2SIGMA_RAD * lever
        console.print(
            f"anchor: thesis 8.2, ±50 µm / ±500 µrad within 10 s. Tracker uncertainty at 4 m "
            f"(LTD800, 2σ): ±{TRACKER_POSITION_2SIGMA_M * 1e6:.0f} µm + ±0.02° at the "
            f"{lever * 1e3:.0f} mm lever from the reflector to the capto = ±{bound_p * 1e6:.0f} "
            f"µm and ±{TRACKER_ROTATION_2SIGMA_RAD * 1e6:.0f} µrad",
            markup=False,
        )
        for one in series:
            loop = [
                (r.loop_p_m, r.loop_r_rad)
                for r in one.runs
                if r.loop_p_m is not None and r.loop_r_rad is not None
            ]
            inside = sum(p <= bound_p and r <= TRACKER_ROTATION_2SIGMA_RAD for p, r in loop)
            console.print(
                f"{one.name}: the steered point is within that uncertainty in {inside} of "
                f"{len(loop)} runs",
                markup=False,
            )
    if len(series) == 2:
        base, other = rows(series[0]), rows(series[1])
        for (name, unit, a), (_, _, b) in zip(base, other, strict=True):
            if name.startswith("controller") or "wall" in name:
                ratio = b[0] / a[0] if a[0] and math.isfinite(a[0]) else math.nan
                console.print(
                    f"dashboard/none, p50 of {name}: {b[0]:.3g} / {a[0]:.3g} {unit} = {ratio:.2f}",
                    markup=False,
                )


def main(
    *,
    runs: int,
    seed0: int,
    cell_file: Path | None,
    task_file: Path | None,
    bus: BusOptions | None,
    dashboard: bool,
) -> None:
    cell = load_cell(cell_file)
    series = run_bench(
        runs=runs,
        seed0=seed0,
        cell=cell,
        task_file=task_file or DEFAULT_TASK_FILE,
        bus=bus,
        dashboard=dashboard,
    )
    print_tables(series)
