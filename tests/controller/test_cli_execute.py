"""``cell execute`` driven as a user does.

Inputs are checked before anything connects, so those tests run the plain command line in
this process. Runs that need a cell go through ``tests/controller/sim_cli.py`` in a
subprocess: the real command line and controller with the simulated cell in-process as the
device layer. (The hexapod file's run, as a fresh clone's README command, is in
tests/controller/test_e2e_agents.py.)
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.report import read_report
from cell.store import Store
from cell.tasks import ENTRY_POINT_GROUP
from tests.controller.harness import MOVES, start_until

ROOT = Path(__file__).resolve().parents[2]
SIM_CLI = ROOT / "tests" / "controller" / "sim_cli.py"
HEXAPOD = ROOT / "tasks" / "hexapod.xml"
A_P, A_R = 5e-5, 5e-4


def env(**extra: str) -> dict[str, str]:
    environment = dict(os.environ)
    environment["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT), *filter(None, [extra.pop("PYTHONPATH", "")])]
    )
    environment.update(extra)
    return environment


def cell(
    *args: str, cwd: Path, sim: bool = True, stdin: int | None = subprocess.DEVNULL, **extra: str
) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, str(SIM_CLI)] if sim else [sys.executable, "-m", "cell"]
    return subprocess.run(
        [*command, *args],
        cwd=cwd,
        env=env(**extra),
        capture_output=True,
        text=True,
        timeout=600,
        stdin=stdin,
    )


def only_report(runs: Path, task_file: str = "") -> Path:
    (report,) = runs.glob(f"*{task_file}*/report.json")
    return report


@pytest.fixture(scope="module")
def calibrated_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A user's folder where ``cell execute tasks/calibrate.xml --yes`` ran (the README's
    first command)."""
    where = tmp_path_factory.mktemp("user")
    result = cell("execute", str(ROOT / "tasks" / "calibrate.xml"), "--yes", cwd=where)
    assert result.returncode == 0, result.stderr + result.stdout
    return where


@pytest.fixture(scope="module")
def hexapod_run(calibrated_folder: Path) -> tuple[Path, subprocess.CompletedProcess[str]]:
    where = calibrated_folder
    result = cell("execute", str(HEXAPOD), "--yes", "--report", "copy/report.json", cwd=where)
    return where, result


def test_the_hexapod_file_runs_to_its_verification_from_any_folder(
    hexapod_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    """Every task runs; the exit code is the verification's decision (this in-process cell
    of seed 7 releases the module truly about 70 µm off, and the verification says so)."""
    where, result = hexapod_run
    path = only_report(where / "runs", "hexapod")  # the runs folder is where the user is
    report = read_report(path)
    assert all(t.status == "completed" for t in report.tasks[:-1]), result.stdout
    verify = report.tasks[-1]
    assert verify.type == "verify"
    assert report.status == verify.status
    assert result.returncode == (0 if report.status == "completed" else 1), result.stderr
    if report.status != "completed":
        assert "measured out of tolerance" in (verify.error or "")
    assert report.simulation
    adjusts = [t for t in report.tasks if t.type == "adjust"]
    assert adjusts
    for task in adjusts:
        assert task.residual is not None
        assert task.residual.position_m <= A_P
        assert task.residual.rotation_rad <= A_R
        assert task.truth_residual is not None
    assert (where / "copy" / "report.json").read_text() == path.read_text()
    assert "adjust" in result.stdout
    assert "iteration" in result.stdout
    assert f"run {report.run_id}: {report.status}" in result.stdout
    verify = report.tasks[-1]
    assert verify.type == "verify"
    assert verify.residual is not None
    assert verify.truth_verified is not None
    assert "verify" in result.stdout
    assert {c.name for c in report.calibrations} == {
        "T_world_base", "T_flange_reflector", "T_capto_reflector", "T_c2_capto"
    }  # fmt: skip
    assert report.nominal_relations == []


def test_a_run_on_nominal_relations_is_refused_unless_allowed(tmp_path: Path) -> None:
    refused = cell("execute", str(HEXAPOD), "--yes", cwd=tmp_path)
    assert refused.returncode == 2, refused.stderr + refused.stdout
    assert (
        f"{HEXAPOD}:23: probe 'probe-hexapod' would use T_capto_reflector nominal" in refused.stderr
    )
    assert "calibrate it first with <calibrate-adapter>" in refused.stderr
    assert "would use T_c2_capto nominal" in refused.stderr
    assert "<calibrate-chuck>" in refused.stderr
    assert "--allow-nominal" in refused.stderr
    assert not list((tmp_path / "runs").glob("*/report.json"))
    allowed = cell("execute", str(HEXAPOD), "--yes", "--allow-nominal", cwd=tmp_path)
    report = read_report(only_report(tmp_path / "runs"))
    assert report.allow_nominal
    names = {r.name for r in report.nominal_relations}
    assert names >= {"T_world_base", "T_flange_reflector", "T_capto_reflector", "T_c2_capto"}
    assert all(r.calibrated_by for r in report.nominal_relations)
    assert "nominal T_c2_capto (calibrate it with calibrate-chuck)" in allowed.stdout
    # The docking's push is in the uncalibrated T_c2_capto: the module is off, and either its
    # rest does not come within the adjust's tolerance or the verification measures it out.
    assert allowed.returncode == 1, allowed.stderr + allowed.stdout
    assert report.status == "failed"
    (failed,) = [t for t in report.tasks if t.status == "failed"]
    assert failed.error is not None
    if failed.type == "adjust":
        assert "at rest under soft servo" in failed.error
        assert "(a_p 30 µm, a_r 300 µrad; U(P) = " in failed.error
    else:
        assert failed.type == "verify"
        assert "measured out of tolerance" in failed.error
        assert "(tolerance 50 µm / 500 µrad)" in failed.error
    assert "✗" in allowed.stdout


def test_runs_show_reads_the_run_back(
    hexapod_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    where, _ = hexapod_run
    shown = cell("runs", "show", "latest", cwd=where, sim=False)
    assert shown.returncode == 0, shown.stderr
    assert "completed" in shown.stdout
    assert "adjust" in shown.stdout


def cell_here(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The plain command line in this process, for what is refused before anything connects."""
    with contextlib.chdir(cwd):
        result = CliRunner().invoke(app, list(args), prog_name="cell")
    return subprocess.CompletedProcess(list(args), result.exit_code, result.stdout, result.stderr)


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        (MOVES.replace('to="b" point', 'to="c" point'), 13, "refers to location 'c'"),
        (MOVES.replace('speed="200"', 'speed="-1"'), 12, "speed"),
        (MOVES.replace("</sequence>", "<sequence>"), 16, "not well-formed XML"),
    ],
    ids=["unknown-location", "bad-number", "not-xml"],
)
def test_an_invalid_file_exits_2_at_its_line_before_anything_connects(
    tmp_path: Path, text: str, line: int, message: str
) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(text)
    result = cell_here("execute", str(path), "--yes", cwd=tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert f"{path}:{line}:" in result.stderr
    assert message in result.stderr
    assert "nothing was run" in result.stderr
    assert not (tmp_path / "runs").exists()


def test_messages_need_a_terminal_or_yes(tmp_path: Path) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    result = cell_here("execute", str(path), cwd=tmp_path)
    assert result.returncode == 2
    assert f"{path}:10: message 'reflector' needs an operator's acknowledgement" in result.stderr
    assert "pass --yes" in result.stderr


def test_bad_options_and_missing_files_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    bad = cell_here(
        "execute", str(path), "--yes", "--save", "x.rrd", "--no-recording", cwd=tmp_path
    )
    assert bad.returncode == 2
    assert "give --save PATH or --no-recording, not both" in bad.stderr
    missing = cell_here("execute", "nowhere.xml", cwd=tmp_path)
    assert missing.returncode == 2
    assert "nowhere.xml: no such task file" in missing.stderr
    cell_file = tmp_path / "cell.toml"
    cell_file.write_text('id = "lab"\n[robot]\nmodel = "KR120"\n')
    wrong = cell_here("execute", str(path), "--cell", str(cell_file), cwd=tmp_path)
    assert wrong.returncode == 2
    assert "cell.toml" in wrong.stderr
    (tmp_path / "out").mkdir()
    folder = cell_here("execute", str(path), "--yes", "--report", "out", cwd=tmp_path)
    assert folder.returncode == 2
    assert "--report out: is a folder; give a file path" in folder.stderr
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("*/report.json"))


def test_a_device_lost_mid_run_fails_it_stops_the_robot_and_resume_finishes(
    tmp_path: Path,
) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    failed = cell(
        "execute",
        str(path),
        "--yes",
        "--allow-nominal",
        cwd=tmp_path,
        CELL_TEST_FAULT="lose:tracker/t1:2",
    )
    assert failed.returncode == 1, failed.stderr
    assert "robot/r1: stopped" in failed.stderr
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "failed"
    assert [t.status for t in report.tasks] == ["completed", "completed", "failed", "not_run"]
    assert "tracker/t1" in report.tasks[2].error
    assert "tracker/t1" in report.error
    with Store.open(tmp_path / "runs", create=False) as store:
        assert store.integrity_check() == "ok"
        assert [f.device for f in store.faults(report.run_id)] == ["tracker/t1"]
        assert store.run(report.run_id).status == "failed"
    # a changed file is refused, the same file resumes at the task that failed
    changed = tmp_path / "changed.xml"
    changed.write_text(MOVES.replace('x="4040"', 'x="4041"'))
    refused = cell(
        "execute", str(changed), "--yes", "--allow-nominal", "--resume", report.run_id, cwd=tmp_path
    )
    assert refused.returncode == 2
    assert "it changed; start a new run instead" in refused.stderr
    resumed = cell(
        "execute", str(path), "--yes", "--allow-nominal", "--resume", report.run_id, cwd=tmp_path
    )
    assert resumed.returncode == 0, resumed.stderr + resumed.stdout
    again = read_report(only_report(tmp_path / "runs"))
    assert again.run_id == report.run_id
    assert again.status == "completed"
    assert [t.status for t in again.tasks] == ["completed"] * 4
    assert again.tasks[2].residual.position_m <= A_P
    assert "resuming at task 3" in resumed.stdout


def test_a_kill_9_leaves_a_consistent_journal_that_resumes(tmp_path: Path) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [sys.executable, str(SIM_CLI), "execute", str(path), "--yes", "--allow-nominal"],
        cwd=tmp_path,
        env=env(),
        marker="iteration 0",
        stderr=subprocess.DEVNULL,
    )
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    with sqlite3.connect(tmp_path / "runs" / "cell.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        (run_id, status) = db.execute("SELECT run_id, status FROM runs").fetchone()
        assert status == "running"  # the process is gone: `cell runs` says interrupted
        rows = db.execute("SELECT task_index, status FROM tasks ORDER BY task_index").fetchall()
        assert rows[:2] == [(0, "completed"), (1, "completed")]
        assert all(s in ("completed", "running") for _, s in rows)
    shown = cell_here("runs", cwd=tmp_path)
    assert "interrupted" in shown.stdout
    resumed = cell(
        "execute", str(path), "--yes", "--allow-nominal", "--resume", run_id, cwd=tmp_path
    )
    assert resumed.returncode == 0, resumed.stderr + resumed.stdout
    report = read_report(tmp_path / "runs" / run_id / "report.json")
    assert report.status == "completed"


def test_ctrl_c_stops_the_robot_and_aborts_the_run_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [sys.executable, str(SIM_CLI), "execute", str(path), "--yes", "--allow-nominal"],
        cwd=tmp_path,
        env=env(),
        marker="to-b",
    )
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 1, out + err
    assert "Ctrl-C: stopping the robot" in out
    assert "robot/r1: stopped" in err
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "aborted"
    assert "Ctrl-C" in report.error


PLUGIN = '''
"""A process the core does not know, from its own package."""

from __future__ import annotations

from pydantic import Field

from cell.tasks import TaskHandler, TaskModel, TaskStatus, TaskType


class CountTask(TaskModel):
    NAMESPACE = "urn:acme:cell-tasks:1"
    ELEMENT = "count"

    to: int = Field(3, ge=1)


class CountHandler(TaskHandler[CountTask]):
    def update(self) -> TaskStatus:
        self.iterations = (self.iterations or 0) + 1
        return TaskStatus.COMPLETED if self.iterations >= self.task.to else TaskStatus.RUNNING


TASK_TYPES = [TaskType(CountTask, CountHandler)]
'''


def test_a_plug_in_task_type_runs_through_its_entry_point(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "acme_count.py").write_text(textwrap.dedent(PLUGIN))
    info = site / "acme_count-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-count\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\ncount = acme_count:TASK_TYPES\n"
    )
    path = tmp_path / "count.xml"
    path.write_text(
        '<tasks xmlns="urn:cell:tasks:1" xmlns:acme="urn:acme:cell-tasks:1" version="1">\n'
        '  <sequence>\n    <acme:count id="four" to="4"/>\n  </sequence>\n</tasks>\n'
    )
    result = cell("execute", str(path), cwd=tmp_path, PYTHONPATH=str(site))
    assert result.returncode == 0, result.stderr + result.stdout
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "completed"
    (task,) = report.tasks
    assert task.type == "{urn:acme:cell-tasks:1}count"
    assert task.iterations == 4
    data = json.loads(only_report(tmp_path / "runs").read_text())
    assert data["tasks"][0]["status"] == "completed"


def test_calibrate_then_drill_run_through_the_command_line(calibrated_folder: Path) -> None:
    """After tasks/calibrate.xml, a hole of tasks/drill.xml, as a user runs it: the bushing's
    and the frame's calibrations are used, the hole is drilled and verified with the ball."""
    drill = (ROOT / "tasks" / "drill.xml").read_text(encoding="utf-8")
    start, end = (
        drill.index('    <drill id="drill-h2"'),
        drill.index('    <message id="remove-drill">'),
    )
    drill = (drill[:start] + drill[end:]).replace('holes="h1 h2 h3 h4"', 'holes="h1"')
    path = calibrated_folder / "one-hole.xml"
    path.write_text(drill)
    result = cell("execute", str(path), "--yes", cwd=calibrated_folder)
    assert result.returncode == 0, result.stderr + result.stdout
    report = read_report(only_report(calibrated_folder / "runs", "one-hole"))
    kinds = {t.type: t for t in report.tasks}
    assert kinds["drill"].status == "completed"
    assert kinds["drill"].truth_hole_position_error_m is not None
    assert kinds["drill"].residual.position_m <= A_P
    assert kinds["verify"].verified[0].name == "h1"
    names = {c.name for c in report.calibrations}
    assert names >= {"T_reflector_bushing", "T_capto_frame", "T_capto_reflector"}
    bushing = next(c for c in report.calibrations if c.name == "T_reflector_bushing")
    assert bushing.valid_for == {"mount": "c2", "depth_m": 0.003}
    assert bushing.uncertainty_k2 is not None
    assert {c.name for c in report.calibrations} >= {"T_world_base", "T_flange_reflector"}


def test_a_cell_with_its_estop_raised_runs_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from contextlib import contextmanager

    from cell.controller.session import ExecuteOptions, execute
    from devices.inproc import connect_inproc

    @contextmanager
    def estopped(cell, **options):  # type: ignore[no-untyped-def]
        with connect_inproc(cell, **options) as connected:
            connected.clients.press_estop("the guard door is open")
            yield connected

    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    options = ExecuteOptions(file=path, yes=True, runs_dir=tmp_path / "runs")
    assert execute(options, connector=estopped) == 1
    err = capsys.readouterr().err
    assert "cell execute: the cell is not ready: the cell's e-stop is active" in err
    assert "cell estop --reset" in err
    assert f"{path}: nothing was run" in err
    with Store.open(tmp_path / "runs") as store:
        assert store.runs() == []
