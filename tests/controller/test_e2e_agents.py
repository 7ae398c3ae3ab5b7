"""``cell execute`` against the simulated cell's agents as processes (`cell.launcher.SimCell`).

A fresh clone's README command: nothing is running, so ``cell execute`` starts the
simulated cell itself; and what it says when no cell answers. The runs against a
simulated cell that is already running are in tests/agents/test_simcell.py.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.report import RunReport, read_report
from cell.store import Store
from tests.controller.harness import MOVES, execute, only_report, without_verify

ROOT = Path(__file__).resolve().parents[2]
HEXAPOD = ROOT / "tasks" / "hexapod.xml"
A_P, A_R = 5e-5, 5e-4


CALIBRATION = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" name="short calibration">
  <sequence>
    <message id="prepare"><text>Mount the reflector on c2.</text>
      <simulate action="mount-reflector" body="c2"/></message>
    <calibrate-adapter id="adapter" target="frame-1" face-points="4" flat-points="2"
                       point-window="0.5" window="1"/>
    <message id="back"><text>Move the reflector back to c2.</text>
      <simulate action="mount-reflector" body="c2"/></message>
    <calibrate-chuck id="chuck" method="chuck" probe-window="1"/>
  </sequence>
</tasks>
"""
"""tasks/calibrate.xml's adapter and chuck calibrations, with few points (the full file runs
some two minutes of the cell's time on the agents, in real time)."""


@pytest.mark.slow
def test_a_fresh_clone_calibrates_with_the_ball_and_runs_the_hexapod_on_the_agents(
    tmp_path: Path,
) -> None:
    """The ball prism and the calibrations across processes (the tracker agent places the
    ball and measures it in 3DOF, the robot agent publishes the bodies it rests on), on a
    simulated cell that ``cell execute`` starts itself; then the hexapod uses them."""
    calibration = tmp_path / "calibrate.xml"
    calibration.write_text(CALIBRATION)
    calibrated = execute(str(calibration), "--yes", "--no-recording", cwd=tmp_path)
    assert calibrated.returncode == 0, calibrated.stdout + calibrated.stderr
    assert "starting the simulated cell here" in calibrated.stdout
    assert "plain TCP on loopback: no TLS and no access control" in calibrated.stdout  # says so
    report = read_report(only_report(tmp_path / "runs"))
    adapter, chuck = report.tasks[1], report.tasks[3]
    assert adapter.saved == ["T_capto_reflector"]
    assert chuck.saved == ["T_c2_capto"]
    for task in (adapter, chuck):
        assert task.uncertainty_k2 is not None
        assert task.truth_residual is not None
        assert task.truth_residual.position_m < 100e-6  # the nominal adapter is off 0.1 mm
    with Store.open(tmp_path / "runs") as store:
        assert store.faults(report.run_id) == []  # every re-acquisition waited for
        saved = store.latest_calibration("T_capto_reflector")
        assert saved is not None
        assert saved.detail["points"] == 4 + 3 * 2
    core = tmp_path / "hexapod-core.xml"
    core.write_text(without_verify(HEXAPOD))
    result = execute(
        str(core), "--yes", "--allow-nominal", "--report", "copy/report.json", cwd=tmp_path
    )
    assert result.returncode == 0, result.stdout + result.stderr
    (path,) = (tmp_path / "runs").glob("*hexapod-core*/report.json")
    report = read_report(path)
    assert report.status == "completed"
    assert (tmp_path / "copy" / "report.json").read_text() == path.read_text()
    assert f"run {report.run_id}: completed" in result.stdout
    with contextlib.chdir(tmp_path):
        shown = CliRunner().invoke(app, ["runs", "show", "latest"], prog_name="cell")
    assert shown.exit_code == 0, shown.stderr
    assert "completed" in shown.stdout
    assert {c.name for c in report.calibrations} == {"T_capto_reflector", "T_c2_capto"}
    assert {r.name for r in report.nominal_relations} == {"T_world_base", "T_flange_reflector"}
    for task in report.tasks:
        assert task.status == "completed"
        if task.type in ("dock", "adjust"):
            assert task.residual is not None
            assert task.residual.position_m <= A_P
            assert task.residual.rotation_rad <= A_R
            assert task.truth_residual is not None
            assert task.truth_loop_residual is not None
    _the_recording_shows_the_report(tmp_path / "runs", report)


def _the_recording_shows_the_report(runs: Path, report: RunReport) -> None:
    """The run's recording.rrd, read back: the scene, ε per iteration as journalled, whose
    last values per task are the report's residuals, and every task in the log in order."""
    from dashboard_rrd import read_rrd

    from cell.dashboard import scene, series

    rrd = read_rrd(runs / report.run_id / "recording.rrd")
    expected = {scene.TRACKER, scene.BEAM, scene.LINKS, scene.FLANGE, scene.REFLECTOR}
    expected |= {f"{scene.COMPENSATION}/{name}" for name in ("B", "L", "R", "S")}
    expected |= {"/world/modules/hexapod-1/body", "/world/modules/hexapod-1/probed"}
    expected |= {"/world/modules/hexapod-1/reference", "/log/tasks", "/status"}
    assert expected <= rrd.paths, sorted(expected - rrd.paths)
    with Store.open(runs) as store:
        journal = store.iterations(report.run_id)
    eps_p = [row[0] for row in rrd.series(series.EPS_P)]
    eps_r = [row[0] for row in rrd.series(series.EPS_R)]
    assert eps_p == pytest.approx([i.eps_p_m * 1e6 for i in journal], rel=1e-9)
    assert eps_r == pytest.approx([i.eps_r_rad * 1e6 for i in journal], rel=1e-9)
    compensated = [t for t in report.tasks if t.residual is not None]
    assert [t.type for t in compensated] == ["dock", "adjust"]
    for task in compensated:
        last = [i for i in journal if i.task_index == task.index][-1]
        if task.rest is not None:  # an adjust that rests: its residual is the last rest's
            assert task.residual == task.rest.residual
            assert last.status == "converged"
            continue
        assert last.eps_p_m == task.residual.position_m
        assert last.eps_r_rad == task.residual.rotation_rad
    texts = rrd.texts("/log/tasks")
    started = [t.split()[1] for t in texts if t.startswith("▶")]
    finished = [t.split()[1] for t in texts if t.startswith("✓")]
    assert started == finished == [t.id for t in report.tasks]


def test_without_agents_no_sim_and_a_dead_router_say_where_they_looked(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cell.bus import free_endpoint
    from cell.cli import app

    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    runner = CliRunner()
    with contextlib.chdir(tmp_path):  # in this process: the refusal is what is tested
        alone = runner.invoke(app, ["execute", str(path), "--yes", "--no-sim"])
        nowhere = free_endpoint()
        dead = runner.invoke(app, ["execute", str(path), "--yes", "--connect", nowhere])
    assert alone.exit_code == 1
    assert "no agents of cell 'lab' answer at tls/localhost:7447" in alone.stderr
    assert "not tried: no TLS keys for 'controller'" in alone.stderr  # nor silently plain
    assert "or tcp/127.0.0.1:7447" in alone.stderr  # a `cell sim` on this host
    assert dead.exit_code == 1
    assert "cell execute: controller: cannot open a zenoh session" in dead.stderr
    assert nowhere in dead.stderr


SHORT_PATH = """<?xml version="1.0" encoding="UTF-8"?>
<tasks xmlns="urn:cell:tasks:1" version="1" name="short path" length-unit="mm">
  <sequence>
    <polyline id="air" point="tcp" speed="40" pause="1" approach-speed="250">
{waypoints}
    </polyline>
  </sequence>
</tasks>
"""


@pytest.mark.slow
def test_a_path_runs_on_the_agents_and_its_correction_runs_too(tmp_path: Path) -> None:
    """move_path over the bus, the CMM's samples journaled, cell correct, and the corrected
    file run again: the machining cell's agents, 100 mm above the part, in the air."""
    from cell.celldesc import load_cell
    from cell.launcher import SimCell

    machining = ROOT / "cell" / "data" / "machining_cell.toml"
    waypoints = "\n".join(
        f'      <waypoint><position x="2400" y="{y}" z="-350"/>'
        '<quaternion q0="0" q1="0" q2="1" q3="0"/></waypoint>'
        for y in range(60, -61, -15)
    )
    path = tmp_path / "path.xml"
    path.write_text(SHORT_PATH.format(waypoints=waypoints))
    corrected = tmp_path / "corrected.xml"
    with SimCell(load_cell(machining), runs_dir=tmp_path / "sim") as sim:
        connect = (
            "--cell",
            str(machining),
            "--connect",
            sim.endpoint,
            "--no-recording",
            "--allow-nominal",  # the chuck's relation: no task of this cell calibrates it
        )
        first = execute(str(path), "--yes", *connect, cwd=tmp_path)
        assert first.returncode == 0, first.stdout + first.stderr
        assert "path air:" in first.stdout
        correct = subprocess.run(
            [
                sys.executable,
                "-m",
                "cell",
                "correct",
                "latest",
                "--task",
                "air",
                "--out",
                str(corrected),
            ],
            cwd=tmp_path,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert correct.returncode == 0, correct.stdout + correct.stderr
        assert "9 points (as many as before)" in correct.stdout
        second = execute(str(corrected), "--yes", *connect, cwd=tmp_path)
        assert second.returncode == 0, second.stdout + second.stderr
    assert len(list((tmp_path / "runs").glob("*/path-1-air.json"))) == 2
