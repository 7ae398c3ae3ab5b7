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
from tests.controller.harness import MOVES, only_report, start_until

ROOT = Path(__file__).resolve().parents[2]
SIM_CLI = ROOT / "tests" / "controller" / "sim_cli.py"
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
    failed = cell("execute", str(path), "--yes", cwd=tmp_path, CELL_TEST_FAULT="lose:tracker/t1:2")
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
    refused = cell("execute", str(changed), "--yes", "--resume", report.run_id, cwd=tmp_path)
    assert refused.returncode == 2
    assert "it changed; start a new run instead" in refused.stderr
    resumed = cell("execute", str(path), "--yes", "--resume", report.run_id, cwd=tmp_path)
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
        [sys.executable, str(SIM_CLI), "execute", str(path), "--yes"],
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
    resumed = cell("execute", str(path), "--yes", "--resume", run_id, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr + resumed.stdout
    report = read_report(tmp_path / "runs" / run_id / "report.json")
    assert report.status == "completed"


def test_ctrl_c_stops_the_robot_and_aborts_the_run_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [sys.executable, str(SIM_CLI), "execute", str(path), "--yes"],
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


def test_calibrate_then_drill_run_through_the_command_line(tmp_path: Path) -> None:
    """The task types the hexapod file lacks, as a user runs them: the calibration is saved
    and used by the drilling, which reports the true error of its hole; the robot goes
    home before the drill is mounted, as a tool change needs."""
    drill = (ROOT / "tasks" / "drill.xml").read_text(encoding="utf-8")
    start, end = (
        drill.index('    <drill id="drill-h2"'),
        drill.index('    <message id="remove-drill">'),
    )
    drill = drill[:start] + drill[end:]
    drill = drill.replace(
        "  <sequence>\n",
        '  <sequence>\n    <message id="prepare"><text>Mount the reflector on c2.</text>\n'
        '      <simulate action="mount-reflector" body="c2"/></message>\n'
        '    <calibrate id="calibrate" around="calibration-centre" mount="c2" poses="6"/>\n'
        '    <move id="home" to="home" speed="250"/>\n',
    )
    drill = drill.replace(
        "  <references>\n",
        '  <references>\n    <location id="calibration-centre">'
        '<position x="4000" y="-100" z="-250"/>\n'
        '      <quaternion q0="0" q1="0" q2="0.70710678" q3="-0.70710678"/></location>\n'
        '    <location id="home"><position x="4100" y="0" z="100"/>'
        '<quaternion q0="0" q1="0" q2="1" q3="0"/></location>\n',
    )
    path = tmp_path / "calibrate-and-drill.xml"
    path.write_text(drill)
    result = cell("execute", str(path), "--yes", cwd=tmp_path)
    assert result.returncode == 0, result.stderr + result.stdout
    report = read_report(only_report(tmp_path / "runs"))
    kinds = {t.type: t for t in report.tasks}
    assert kinds["calibrate"].saved == ["T_world_base", "T_flange_reflector"]
    assert kinds["drill"].status == "completed"
    assert kinds["drill"].truth_hole_position_error_m is not None
    assert kinds["drill"].residual.position_m <= A_P
    assert {c.name for c in report.calibrations} >= {"T_world_base", "T_flange_reflector"}


def test_a_cell_with_its_estop_raised_runs_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from contextlib import contextmanager

    from cell.controller.session import ExecuteOptions, execute
    from tests.controller.simcell import connect_double

    @contextmanager
    def estopped(cell, **options):  # type: ignore[no-untyped-def]
        with connect_double(cell, **options) as connected:
            connected.clients.press_estop("the guard door is open")
            yield connected

    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    options = ExecuteOptions(file=path, yes=True, runs_dir=tmp_path / "runs")
    assert execute(options, connector=estopped) == 1
    err = capsys.readouterr().err
    assert "cell execute: the cell is not ready: the cell's e-stop is active" in err
    assert "cell estop --clear" in err
    assert f"{path}: nothing was run" in err
    with Store.open(tmp_path / "runs") as store:
        assert store.runs() == []
