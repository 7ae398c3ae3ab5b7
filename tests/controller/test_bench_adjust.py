"""cell.bench.adjust: the benchmark's runs and table, on the in-process simulated cell."""

from __future__ import annotations

import io

from rich.console import Console

from cell.bench.adjust import DEFAULT_TASK_FILE, print_tables, rows, run_bench
from cell.celldesc import load_cell
from tests.controller.simcell import connect_double


def test_the_benchmark_measures_each_seeded_adjust_and_prints_the_table() -> None:
    lines: list[str] = []
    series = run_bench(
        runs=2,
        seed0=3,
        cell=load_cell(),
        task_file=DEFAULT_TASK_FILE,
        bus=None,
        dashboard=False,
        connector=connect_double,
        progress=lines.append,
    )
    (one,) = series
    assert [r.seed for r in one.runs] == [3, 4]
    assert all(r.status == "completed" for r in one.runs), [r.error for r in one.runs]
    for run in one.runs:
        assert run.corrections is not None
        assert run.eps_p_m is not None
        assert run.eps_p_m <= 5e-5
        assert run.true_p_m is not None
        assert len(run.compute_s) == len(run.total_s) == run.corrections + 1
        assert all(0.0 < c <= t for c, t in zip(run.compute_s, run.total_s, strict=True))
    assert len(lines) == 2
    table = dict((name, stats) for name, _, stats in rows(one))
    assert table["corrections after the approach"][2] == max(r.corrections for r in one.runs)
    out = io.StringIO()
    print_tables(series, Console(file=out, width=200))
    text = out.getvalue()
    assert "2 completed" in text
    assert "controller / iteration" in text
    assert "anchor: thesis 8.2" in text
