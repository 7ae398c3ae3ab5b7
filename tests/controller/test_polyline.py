"""The path task on the in-process machining cell, and ``cell correct`` on its run."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cell import taskxml
from cell.celldesc import load_cell
from cell.cli import app
from cell.controller.executor import NominalRefusedError
from cell.correction.pipeline import analyse
from cell.correction.record import PathRecord
from cell.protocol import PathDeviation
from cell.reachability import default_inverse_kinematics
from cell.tasks import Environment
from tests.controller.harness import TASKS, Cell

MACHINING = Path(__file__).resolve().parents[2] / "cell" / "data" / "machining_cell.toml"


@pytest.fixture(scope="module")
def machined(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Cell, str]]:
    cell = Cell(tmp_path_factory.mktemp("runs"), load_cell(MACHINING))
    result = cell.run(cell.load(TASKS / "contour.xml"))
    assert result.report.status == "completed", result.report
    yield cell, result.report.run_id
    cell.close()


def _record(cell: Cell, run_id: str) -> PathRecord:
    (path,) = (cell.runs_dir / run_id).glob("path-*-contour.json")
    return PathRecord.model_validate_json(path.read_bytes())


def test_the_path_and_its_pause_are_journaled(machined: tuple[Cell, str]) -> None:
    cell, run_id = machined
    record = _record(cell, run_id)
    assert len(record.points) == 40
    assert record.cut == (4, 35)
    times = np.array([s.t_s for s in record.samples])
    assert np.median(np.diff(times)) == pytest.approx(1 / 30.0, rel=0.01)  # the C-track
    program, _ = record.programs()
    assert times[-1] - times[0] >= record.pause_s + program.duration_s
    analysis = analyse(record)
    assert analysis.sync.noise_m == pytest.approx(0.05e-3, rel=0.2)
    assert 2e-3 < analysis.stats.mean_norm_m < 3.2e-3  # the seed's millimetres (table 2)
    (task,) = [t for t in cell.store.tasks(run_id) if t.task_id == "contour"]
    assert task.status == "completed"


def test_the_error_along_the_path_is_published(machined: tuple[Cell, str]) -> None:
    cell, run_id = machined
    (event,) = [e for e in cell.recorder.of(PathDeviation) if e.run_id == run_id]
    assert event.task_id == "contour"
    assert event.correction_pass == 0
    assert len(event.arc_m) == len(event.error_m) > 100
    assert np.all(np.diff(event.arc_m) > 0.0)
    mean = np.linalg.norm(np.mean(event.error_m, axis=0))
    assert mean == pytest.approx(analyse(_record(cell, run_id)).stats.mean_norm_m, rel=0.05)


def test_a_corrected_task_file_validates_and_runs(
    machined: tuple[Cell, str], tmp_path: Path
) -> None:
    cell, run_id = machined
    out = tmp_path / "corrected.xml"
    krl, rapid = tmp_path / "contour.src", tmp_path / "contour.mod"
    result = CliRunner().invoke(
        app,
        [
            "correct",
            run_id,
            "--task",
            "contour",
            "--out",
            str(out),
            "--runs-dir",
            str(cell.runs_dir),
            "--krl",
            str(krl),
            "--rapid",
            str(rapid),
        ],
        prog_name="cell",
    )
    assert result.exit_code == 0, result.output
    assert "40 points (as many as before)" in result.output
    environment = Environment.for_cell(cell.description, cell.store, default_inverse_kinematics())
    validation = taskxml.validate(out, environment=environment)
    assert validation.sequence is not None, [str(p) for p in validation.problems]
    (path,) = [t for t in validation.sequence.tasks if t.id == "contour"]
    assert len(path.waypoints) == len(path.targets) == 40
    assert path.correction_pass == 1
    assert krl.read_text().count("LIN ") == 40
    assert rapid.read_text().count("MoveL ") == 40
    # The next part: a fresh cell of the same seed (the first part's edge is cut already).
    fresh = Cell(cell.runs_dir, cell.description)
    try:
        again = fresh.run(fresh.load(out))
        assert again.report.status == "completed"
    finally:
        fresh.close()
    before = analyse(_record(cell, run_id)).stats.mean_norm_m
    after = analyse(_record(cell, again.report.run_id)).stats
    assert after.mean_norm_m < 0.1 * before  # measured by the CMM against the targets


def test_correct_names_what_is_missing(machined: tuple[Cell, str], tmp_path: Path) -> None:
    cell, run_id = machined
    runner = CliRunner()
    args = ["correct", run_id, "--out", str(tmp_path / "x.xml"), "--runs-dir", str(cell.runs_dir)]
    missing = runner.invoke(app, [*args, "--task", "nope"], prog_name="cell")
    assert missing.exit_code == 2
    assert "no path record of task 'nope' (paths recorded in this run: contour)" in missing.output
    unknown = runner.invoke(
        app, ["correct", "nothing", "--task", "contour", *args[2:]], prog_name="cell"
    )
    assert unknown.exit_code == 1
    assert "no run 'nothing'" in unknown.output


def test_the_cutter_tip_through_a_nominal_chuck_relation_is_refused_unless_allowed(
    machined: tuple[Cell, str],
) -> None:
    """The CMM cannot see T_reflector_tcp: a path run on the nominal chuck relation says so
    before it starts (its calibrate task covers T_world_base and T_flange_reflector)."""
    cell, _ = machined
    executor = cell.executor(cell.load(TASKS / "contour.xml"), allow_nominal=False)
    with pytest.raises(NominalRefusedError) as refused:
        executor.prepare()
    message = str(refused.value)
    assert "polyline 'contour' would use T_c2_capto nominal" in message
    assert "--allow-nominal" in message
    assert "T_world_base" not in message  # calibrated by the file's own calibrate task
