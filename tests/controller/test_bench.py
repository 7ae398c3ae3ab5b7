"""cell bench adjust and drill: calibrate then the process file per seed, in simulated time,
judged by the simulation's truth of the final state."""

from __future__ import annotations

import io

from rich.console import Console

from cell.bench import adjust, drill
from cell.bench.seeded import CALIBRATE, run_seeds
from cell.celldesc import load_cell


def test_the_adjust_bench_calibrates_reconfigures_and_judges_the_released_module() -> None:
    seen: list[int] = []
    runs = run_seeds(
        [7], load_cell(), [CALIBRATE, adjust.HEXAPOD], progress=lambda r: seen.append(r.seed)
    )
    (run,) = runs
    assert seen == [7]
    assert [r.task_file.rsplit("/", 1)[-1] for r in run.reports] == ["calibrate.xml", "hexapod.xml"]
    assert run.refused is None
    assert run.reports[0].status == "completed"
    verify = run.last.tasks[-1]
    assert verify.type == "verify"
    assert verify.truth_verified is not None
    assert run.cpu_s > 0.0
    table = {(name, unit): value for name, unit, value in adjust.rows(runs)}
    p50, _, worst = table[("released: true ε_p", "µm")]
    assert p50 == worst == verify.truth_verified.position_m * 1e6
    assert table[("adjust: simulated time, approach included", "s")][0] > 0.5
    assert verify.uncertainty is not None
    u = table[("released: U(P) of the verification (k = 2)", "µm")]
    assert u[0] == verify.uncertainty.position_m * 1e6
    assert table[("adjust: U(P) of that measurement (k = 2)", "µm")][0] > 0.0
    out = io.StringIO()
    adjust.print_report(runs, 1, run.wall_s, Console(file=out, width=200))
    text = out.getvalue()
    assert "in simulated time (devices.inproc: no agents, no bus)" in text
    assert "100 seeds about" in text
    assert "load average" in text
    assert "goal, released module true p95 ≤ 50 µm and ≤ 500 µrad" in text


def test_the_drill_bench_judges_each_hole_by_its_truth() -> None:
    runs = run_seeds([7], load_cell(), [CALIBRATE, drill.DRILL])
    (run,) = runs
    assert run.reports[0].status == "completed"
    drilled = [t for t in run.last.tasks if t.type == "drill" and t.status == "completed"]
    assert drilled
    assert all(t.truth_hole_position_error_m is not None for t in drilled)
    table = {(name, unit): value for name, unit, value in drill.rows(runs)}
    holes = table[("hole: true position error (pre-pressure)", "µm")]
    assert holes[2] == max(t.truth_hole_position_error_m for t in drilled) * 1e6
    assert table[("hole: U(P) of the verification's ball (k = 2)", "µm")][0] > 0.0
    assert table[("drill loop: U(P) of that measurement (k = 2)", "µm")][0] > 0.0
    out = io.StringIO()
    drill.print_report(runs, 1, run.wall_s, Console(file=out, width=200))
    assert "goal, holes with pre-pressure true p95 ≤ 0.1 mm" in out.getvalue()
