"""``cell bench drill``: calibrate, then drill the holes of frame-1, judged by each hole.

Per seed, ``tasks/calibrate.xml`` then ``tasks/drill.xml`` on one new simulated cell
(`cell.bench.seeded`): the frame's capto probed, four 6 mm holes drilled with pre-pressure
(thesis 8.3), then each verified with the ball prism against the plate's own faces. Per
hole: the true position error of the hole as drilled (simulation truth; goal p95 ≤ 0.1 mm,
anchors thesis figs. 8.4-8.5, ±0.1-0.15 mm, and the Bath paper's 0.17-0.10 mm with
feedback), the verification's measured error, the drill loop's measured residual at the
stand-off, its corrections and its simulated time; and the true errors of the calibrations
the holes rest on (the bushing, the drill frame).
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

DRILL = TASKS / "drill.xml"
GOAL_M = 1e-4
"""Issue goal for holes drilled with pre-pressure: true position error p95 ≤ 0.1 mm."""


def _holes(runs: Sequence[SeedRun]) -> list[float]:
    return [
        task.truth_hole_position_error_m
        for run in runs
        for task in tasks_of(run.last, "drill")
        if task.truth_hole_position_error_m is not None
    ]


def rows(runs: Sequence[SeedRun]) -> list[tuple[str, str, tuple[float, float, float]]]:
    drills = [task for run in runs for task in tasks_of(run.last, "drill")]
    measured = [
        item.measured.position_m * 1e6
        for run in runs
        for task in tasks_of(run.last, "verify")
        for item in task.verified
    ]
    drill_s = [
        run.sim_s[(len(run.reports) - 1, task.index)]
        for run in runs
        for task in tasks_of(run.last, "drill")
        if (len(run.reports) - 1, task.index) in run.sim_s
    ]

    def calibration(kind: str, part: str, scale: float) -> list[float]:
        return [
            getattr(task.truth_residual, part) * scale
            for run in runs
            for task in tasks_of(run.reports[0] if run.reports else None, kind)
            if task.truth_residual is not None
        ]

    measured_p = [t.residual.position_m * 1e6 for t in drills if t.residual is not None]
    u_p = [t.uncertainty.position_m * 1e6 for t in drills if t.uncertainty is not None]
    verify_u = [
        task.uncertainty.position_m * 1e6
        for run in runs
        for task in tasks_of(run.last, "verify")
        if task.uncertainty is not None
    ]
    true_p = [t.truth_residual.position_m * 1e6 for t in drills if t.truth_residual is not None]
    corrections = [t.iterations for t in drills if t.iterations is not None]
    bushing, frame = "calibrate-bushing", "calibrate-frame"
    p, r = "position_m", "rotation_rad"
    return [
        ("hole: true position error (pre-pressure)", "µm", stats([e * 1e6 for e in _holes(runs)])),
        ("hole: measured position error (verify, ball)", "µm", stats(measured)),
        ("hole: U(P) of the verification's ball (k = 2)", "µm", stats(verify_u)),
        ("drill loop: measured ε_p at the stand-off", "µm", stats(measured_p)),
        ("drill loop: U(P) of that measurement (k = 2)", "µm", stats(u_p)),
        ("drill loop: true ε_p of the bushing", "µm", stats(true_p)),
        ("drill loop: corrections", "", stats(corrections)),
        ("drill: simulated time per hole", "s", stats(drill_s)),
        ("calibration: T_reflector_bushing true error", "µm", stats(calibration(bushing, p, 1e6))),
        (
            "calibration: T_reflector_bushing true axis tilt",
            "µrad",
            stats(calibration(bushing, r, 1e6)),
        ),
        ("calibration: T_capto_frame true error", "µm", stats(calibration(frame, p, 1e6))),
        ("calibration: T_capto_frame true error", "µrad", stats(calibration(frame, r, 1e6))),
        ("wall time per seed (calibrate + drill)", "s", stats([r.wall_s for r in runs])),
        ("CPU time per seed (calibrate + drill)", "s", stats([r.cpu_s for r in runs])),
    ]


def verdict(runs: Sequence[SeedRun]) -> list[str]:
    holes = _holes(runs)
    done = [r for r in runs if r.status == "completed"]
    p95 = stats(holes)[1]
    inside = sum(e <= GOAL_M for e in holes)
    return [
        f"{len(done)} of {len(runs)} seeds completed (every hole drilled and verified within "
        f"0.1 mm as measured); {len(holes)} holes drilled, {inside} truly within 0.1 mm",
        f"goal, holes with pre-pressure true p95 ≤ 0.1 mm: p95 {p95 * 1e6:.0f} µm: "
        f"{'met' if p95 <= GOAL_M else 'missed'}",
    ]


def print_report(runs: Sequence[SeedRun], jobs: int, wall_s: float, console: Console) -> None:
    seeded.print_report(
        runs,
        jobs,
        wall_s,
        console,
        what="calibrate.xml then drill.xml",
        title="frame-1, judged by each drilled hole",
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
        holes = [
            f"{t.id} {t.truth_hole_position_error_m * 1e6:.0f}"
            for t in tasks_of(run.last, "drill")
            if t.truth_hole_position_error_m is not None
        ]
        figure = f", holes (true µm) {', '.join(holes)}" if holes else ""
        console.print(
            f"seed {run.seed}: {run.status}{figure}, {run.wall_s:.1f} s",
            markup=False,
            soft_wrap=True,
        )

    results = run_seeds(
        range(seed0, seed0 + runs),
        cell,
        [CALIBRATE, task_file or DRILL],
        jobs=jobs,
        progress=progress,
    )
    print_report(results, jobs, time.perf_counter() - started, console)
