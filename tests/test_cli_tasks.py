"""``cell validate``, ``cell schema`` and ``cell runs``, in process and as subprocesses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from lxml import etree
from typer.testing import CliRunner

from cell.cli import app
from cell.compensation import CompensationLoop
from cell.geometry import Pose
from cell.report import Residual, RunReport, TaskReport, write_report
from cell.store import Store
from tests.test_taskxml import INVALID_CASES

ROOT = Path(__file__).resolve().parent.parent
INVALID = ROOT / "tests" / "data" / "invalid"
runner = CliRunner()


def cell(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args), prog_name="cell")
    return result.exit_code, result.stdout, result.stderr


def test_validate_a_good_file_prints_a_summary(tmp_path: Path) -> None:
    code, out, err = cell("validate", "tasks/hexapod.xml", "--runs-dir", str(tmp_path))
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(
        'tasks/hexapod.xml: valid "hexapod-1 reconfiguration", 10 tasks, '
        "lengths in mm, angles in rad, cell 'lab'"
    )
    assert "adjust" in lines[6]
    assert "hexapod-1.ref" in lines[6]
    assert "±30 µm" in lines[6]
    assert not (tmp_path / "cell.sqlite").exists()  # validating creates no store


@pytest.mark.parametrize(("name", "expected"), INVALID_CASES, ids=[c[0] for c in INVALID_CASES])
def test_validate_an_invalid_file_exits_2_with_every_error(
    name: str, expected: list[tuple[int, str]]
) -> None:
    path = f"tests/data/invalid/{name}"
    code, out, err = cell("validate", path)
    assert code == 2
    assert out == ""
    found = [line for line in err.splitlines() if ": warning: " not in line]
    assert (
        found[-1] == f"{path}: {len(expected)} error{'s' * (len(expected) != 1)}; nothing was run"
    )
    for line, (number, text) in zip(found[:-1], expected, strict=True):
        assert line.startswith(f"{path}:{number}: "), line
        assert text in line, line


def test_validate_uses_the_cell_description(tmp_path: Path) -> None:
    other = tmp_path / "cell.toml"
    other.write_text(
        'schema = "cell-description/1"\nid = "bay-2"\n'
        '[[modules]]\nid = "hexapod-7"\nkind = "hexapod"\n'
    )
    code, _, err = cell("validate", "tasks/hexapod.xml", "--cell", str(other))
    assert code == 2
    assert "which is not in cell 'bay-2'; known: hexapod-7" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("id = ")
    code, _, err = cell("validate", "tasks/hexapod.xml", "--cell", str(broken))
    assert code == 1
    assert err.startswith(f"cell validate: {broken}: not valid TOML")


def test_validate_knows_locations_saved_by_earlier_runs(tmp_path: Path) -> None:
    task_file = tmp_path / "redock.xml"
    task_file.write_text(
        '<tasks xmlns="urn:cell:tasks:1" version="1"><sequence>\n'
        '<dock module="hexapod-1" at="hexapod-1.as-found"/>\n<undock module="hexapod-1"/>\n'
        "</sequence></tasks>\n"
    )
    runs = tmp_path / "runs"
    assert cell("validate", str(task_file), "--runs-dir", str(runs))[0] == 2
    with Store.open(runs) as store:
        store.save_location(
            "hexapod-1.as-found", Pose.from_quat([4.0, 0.35, -0.3], [0.0, 0.0, 0.0, 1.0])
        )
    code, out, err = cell("validate", str(task_file), "--runs-dir", str(runs))
    assert code == 0, err
    assert "2 tasks" in out


def test_schema_prints_the_xsd_and_the_report_schema() -> None:
    code, out, _ = cell("schema", "tasks")
    assert code == 0
    assert etree.XMLSchema(etree.fromstring(out.encode())) is not None
    code, out, _ = cell("schema", "report")
    assert code == 0
    assert json.loads(out)["$id"] == "urn:cell:cell-run-report/1"
    code, _, err = cell("schema", "plans")
    assert code == 2  # a usage error
    assert "plans" in err


def _populate(runs: Path) -> tuple[str, str]:
    with Store.open(runs) as store:
        done = store.start_run(
            "tasks/hexapod.xml",
            "ab" * 32,
            cell_id="lab",
            simulation=True,
            task_count=2,
            run_id="20261214-100000-hexapod-aaaa",
        )
        store.start_task(done, 0, type="probe", sourceline=20)
        store.finish_task(done, 0, "completed")
        store.start_task(done, 1, type="adjust", task_id="adjust-hexapod", sourceline=30)
        miss = Pose.from_euler_zyx([3.1e-5, 0.0, 0.0], 2e-4, 0.0, 0.0)
        step = CompensationLoop(Pose.identity()).update(miss, Pose.identity(), 0.0)
        store.record_iteration(done, 1, step)
        store.finish_task(done, 1, "completed")
        store.record_acknowledgement(done, 0, "reflector", by="auto", accepted=True)
        store.finish_run(done, "completed")
        started = store.run(done).started_at
        going = store.start_run(
            "tasks/drill.xml",
            "cd" * 32,
            cell_id="lab",
            simulation=True,
            task_count=8,
            run_id="20261214-110000-drill-bbbb",
        )
        store.start_task(going, 0, type="message", sourceline=17)
        store.record_fault(going, "tracker/t1", "beam_broken", "line of sight lost", 0)
    write_report(
        RunReport(
            run_id=done,
            status="completed",
            task_file="tasks/hexapod.xml",
            task_sha256="ab" * 32,
            cell_id="lab",
            simulation=True,
            started_at=started,
            finished_at=started,
            duration_s=12.5,
            tasks=[
                TaskReport(
                    index=0, type="probe", sourceline=20, status="completed", duration_s=2.0
                ),
                TaskReport(
                    index=1,
                    id="adjust-hexapod",
                    type="adjust",
                    sourceline=30,
                    status="completed",
                    duration_s=7.0,
                    iterations=1,
                    residual=Residual(position_m=3.1e-5, rotation_rad=2e-4),
                    truth_residual=Residual(position_m=4.2e-5, rotation_rad=3e-4),
                ),
            ],
        ),
        runs,
    )
    return done, going


def test_runs_list_and_show(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    done, going = _populate(runs)
    code, out, _ = cell("runs", "--runs-dir", str(runs))
    assert code == 0
    _, first, second = out.splitlines()
    assert first.startswith(going)
    assert "running" in first
    assert "0/8" in first
    assert second.startswith(done)
    assert "completed" in second
    assert "2/2" in second
    assert cell("runs", "list", "--runs-dir", str(runs))[1] == out

    code, out, _ = cell("runs", "show", "20261214-10", "--runs-dir", str(runs))
    assert code == 0
    assert out.splitlines()[0] == f"run {done}: completed (simulation, cell 'lab')"
    assert "residual 31.0 µm / 0.00020 rad; truth 42.0 µm / 0.00030 rad" in out
    assert "1 acknowledgements (0 by the operator, 1 automatic)" in out
    code, out, _ = cell("runs", "show", done, "--json", "--runs-dir", str(runs))
    assert json.loads(out)["run_id"] == done

    code, out, _ = cell("runs", "show", "latest", "--runs-dir", str(runs))
    assert code == 0
    assert out.splitlines()[0] == f"run {going}: running (simulation, cell 'lab'), no report yet"
    assert "tasks (1 of 8 started)" in out
    assert "tracker/t1 beam_broken during task 1: line of sight lost" in out


def test_runs_errors_exit_1_and_say_what_to_do(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    assert cell("runs", "--runs-dir", str(runs)) == (0, f"no runs in {runs} (no cell.sqlite)\n", "")
    _populate(runs)
    code, _, err = cell("runs", "show", "nope", "--runs-dir", str(runs))
    assert code == 1
    assert "no run 'nope'" in err
    assert "`cell runs` lists them" in err
    code, _, err = cell("runs", "show", "20261214", "--runs-dir", str(runs))
    assert code == 1
    assert "matches 2 runs" in err


def subprocess_cell(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "cell", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
        check=False,
    )


@pytest.mark.parametrize(("name", "expected"), INVALID_CASES, ids=[c[0] for c in INVALID_CASES])
def test_validate_in_a_subprocess_gives_exact_lines(
    name: str, expected: list[tuple[int, str]]
) -> None:
    path = f"tests/data/invalid/{name}"
    done = subprocess_cell("validate", path)
    assert done.returncode == 2
    errors = [line for line in done.stderr.splitlines() if ": warning: " not in line][:-1]
    assert [line.split(": ")[0] for line in errors] == [f"{path}:{n}" for n, _ in expected]
    for line, (_, text) in zip(errors, expected, strict=True):
        assert text in line


def test_validate_in_a_subprocess_exit_codes() -> None:
    good = subprocess_cell("validate", "tasks/full-cell.xml")
    assert good.returncode == 0, good.stderr
    assert "34 tasks" in good.stdout.splitlines()[0]
    usage = subprocess_cell("validate")
    assert usage.returncode == 2
    assert "Missing argument" in usage.stderr
    broken = subprocess_cell("validate", "tasks/hexapod.xml", "--cell", "tasks/hexapod.xml")
    assert broken.returncode == 1
    assert broken.stderr.startswith("cell validate: tasks/hexapod.xml: not valid TOML")
