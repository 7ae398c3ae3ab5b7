"""``cell bench adjust``: calibrate, then reconfigure hexapod-1, judged by the released module.

Per seed, ``tasks/calibrate.xml`` then ``tasks/hexapod.xml`` on one new simulated cell
(`cell.bench.seeded`): probe, dock, unlock, adjust (thesis 8.2: ±50 µm / ±0.0005 rad within
10 s), lock, undock, and the verification of the released module through its own Capto.
The table holds p50 / p95 / max over the seeds of

- the adjust's corrections after the approach, its simulated duration and the rests it
  measured under soft servo (``rest-rounds``; none for the thesis's adjust);
- the measured ε_p and ε_r when the adjust ended (what the loop saw), and the true ones of
  the capto then (simulation truth, which the controller never sees);
- the true ε_p and ε_r of the capto after the lock and after the chuck opened (the
  module's wind-up springs back: ``[sim.errors] module_spring_back``);
- the verification's measured ε_p and ε_r of the released module, and their truth: the
  figures the product is judged by (goal: true p95 ≤ 50 µm and ≤ 500 µrad);
- the true errors of the calibrations the chain rests on (the adapter, the chuck);
- the controller's own time per iteration, and the wall time per seed.

``--cell`` takes a cell description, e.g. one whose ``[sim.truth]`` gives a relation its
nominal value, or whose ``[sim.errors]`` scales the tracker's bias or noise or the modules'
spring-back, to find out which error is left.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console

from cell.bench import seeded
from cell.bench.seeded import CALIBRATE, TASKS, SeedRun, run_seeds, stats, tasks_of
from cell.celldesc import load_cell
from cell.controller.progress import terminal_console

HEXAPOD = TASKS / "hexapod.xml"
GOAL_POSITION_M, GOAL_ROTATION_RAD = 50e-6, 5e-4
"""Issue goal for the released hexapod: its true error within the tolerance itself."""

Stats = tuple[float, float, float]
Row = tuple[str, str, Stats]
ADAPTER, CHUCK = "calibrate-adapter", "calibrate-chuck"


def _of(runs: Sequence[SeedRun], kind: str, field: str, part: str, scale: float) -> list[float]:
    values = []
    for run in runs:
        for task in tasks_of(run.last, kind):
            value = getattr(task, field)
            if value is not None:
                values.append(getattr(value, part) * scale if part else value * scale)
    return values


def _calibration_truth(runs: Sequence[SeedRun], kind: str, part: str, scale: float) -> list[float]:
    values = []
    for run in runs:
        for task in tasks_of(run.reports[0] if run.reports else None, kind):
            if task.truth_residual is not None:
                values.append(getattr(task.truth_residual, part) * scale)
    return values


def rows(runs: Sequence[SeedRun]) -> list[Row]:
    """(quantity, unit, (p50, p95, max)) over the seeds' completed tasks."""
    adjust_s = [
        run.sim_s[(len(run.reports) - 1, task.index)]
        for run in runs
        for task in tasks_of(run.last, "adjust")
        if (len(run.reports) - 1, task.index) in run.sim_s
    ]
    compute = [c * 1e3 for run in runs for c, _ in _timings(run)]
    total = [t * 1e3 for run in runs for _, t in _timings(run)]

    def task(kind: str, field: str, part: str = "", scale: float = 1.0) -> Stats:
        return stats(_of(runs, kind, field, part, scale))

    def calibration(kind: str, part: str, scale: float) -> Stats:
        return stats(_calibration_truth(runs, kind, part, scale))

    p, r = "position_m", "rotation_rad"
    return [
        ("adjust: corrections after the approach", "", task("adjust", "iterations")),
        ("adjust: simulated time, approach included", "s", stats(adjust_s)),
        ("adjust: rests measured under soft servo", "", task("adjust", "rest", "rounds")),
        ("adjust: measured ε_p", "µm", task("adjust", "residual", p, 1e6)),
        ("adjust: measured ε_r", "µrad", task("adjust", "residual", r, 1e6)),
        ("adjust: U(P) of that measurement (k = 2)", "µm", task("adjust", "uncertainty", p, 1e6)),
        ("adjust: true ε_p of the capto", "µm", task("adjust", "truth_residual", p, 1e6)),
        ("adjust: true ε_r of the capto", "µrad", task("adjust", "truth_residual", r, 1e6)),
        ("locked: true ε_p of the capto", "µm", task("lock", "truth_residual", p, 1e6)),
        ("locked: true ε_r of the capto", "µrad", task("lock", "truth_residual", r, 1e6)),
        ("undocked: true ε_p of the capto", "µm", task("undock", "truth_residual", p, 1e6)),
        ("undocked: true ε_r of the capto", "µrad", task("undock", "truth_residual", r, 1e6)),
        ("released: measured ε_p (verify)", "µm", task("verify", "residual", p, 1e6)),
        ("released: measured ε_r (verify)", "µrad", task("verify", "residual", r, 1e6)),
        ("released: U(P) of the verification (k = 2)", "µm", task("verify", "uncertainty", p, 1e6)),
        ("released: true ε_p", "µm", task("verify", "truth_verified", p, 1e6)),
        ("released: true ε_r", "µrad", task("verify", "truth_verified", r, 1e6)),
        ("calibration: T_capto_reflector true error", "µm", calibration(ADAPTER, p, 1e6)),
        ("calibration: T_capto_reflector true error", "µrad", calibration(ADAPTER, r, 1e6)),
        ("calibration: T_c2_capto true error", "µm", calibration(CHUCK, p, 1e6)),
        ("calibration: T_c2_capto true error", "µrad", calibration(CHUCK, r, 1e6)),
        ("controller / iteration: frames + law", "ms", stats(compute)),
        ("controller / iteration: + journal + event", "ms", stats(total)),
        ("wall time per seed (calibrate + hexapod)", "s", stats([r.wall_s for r in runs])),
        ("CPU time per seed (calibrate + hexapod)", "s", stats([r.cpu_s for r in runs])),
    ]


def _timings(run: SeedRun) -> list[tuple[float, float]]:
    out = []
    for task in tasks_of(run.last, "adjust"):
        compute, total = run.timings.get(task.index, ([], []))
        out += list(zip(compute, total, strict=True))
    return out


def verdict(runs: Sequence[SeedRun]) -> list[str]:
    """How many seeds completed, verified, and truly ended within the tolerance."""
    done = [r for r in runs if r.status == "completed"]
    truths = [
        task.truth_verified
        for run in runs
        for task in tasks_of(run.last, "verify")
        if task.truth_verified is not None
    ]
    inside = sum(
        t.position_m <= GOAL_POSITION_M and t.rotation_rad <= GOAL_ROTATION_RAD for t in truths
    )
    p95 = stats([t.position_m for t in truths])[1], stats([t.rotation_rad for t in truths])[1]
    met = p95[0] <= GOAL_POSITION_M and p95[1] <= GOAL_ROTATION_RAD
    return [
        f"{len(done)} of {len(runs)} seeds completed (the verification within ±50 µm / "
        f"±500 µrad as measured); the released module truly within it in {inside} of "
        f"{len(truths)}",
        f"goal, released module true p95 ≤ 50 µm and ≤ 500 µrad: p95 {p95[0] * 1e6:.0f} µm, "
        f"{p95[1] * 1e6:.0f} µrad: {'met' if met else 'missed'}",
    ]


def print_report(runs: Sequence[SeedRun], jobs: int, wall_s: float, console: Console) -> None:
    seeded.print_report(
        runs,
        jobs,
        wall_s,
        console,
        what="calibrate.xml then hexapod.xml",
        title="hexapod-1, judged by the released module",
        rows=rows(runs),
        verdict=verdict(runs),
    )


def main(
    *, runs: int, seed0: int, cell_file: Path | None, jobs: int, task_file: Path | None = None
) -> None:
    console = terminal_console()
    cell = load_cell(cell_file)
    started = time.perf_counter()

    def progress(run: SeedRun) -> None:
        verify = next(tasks_of(run.last, "verify"), None)
        truth = verify.truth_verified if verify is not None else None
        figure = (
            f", released {truth.position_m * 1e6:.0f} µm / {truth.rotation_rad * 1e6:.0f} µrad "
            "(true)"
            if truth is not None
            else ""
        )
        console.print(
            f"seed {run.seed}: {run.status}{figure}, {run.wall_s:.1f} s",
            markup=False,
            soft_wrap=True,
        )

    results = run_seeds(
        range(seed0, seed0 + runs),
        cell,
        [CALIBRATE, task_file or HEXAPOD],
        jobs=jobs,
        progress=progress,
    )
    print_report(results, jobs, time.perf_counter() - started, console)
