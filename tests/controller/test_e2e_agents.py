"""``cell execute`` against the simulated cell's agents as processes (`cell.launcher.SimCell`).

The first test is a fresh clone's README command: nothing is running, so ``cell execute``
starts the simulated cell itself. The others share one simulated cell (reset to its seed
before each) and connect to it, as a controller connects to a plant's router.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cell.report import RunReport, read_report
from cell.store import Store
from tests.controller.harness import start_until, without_verify

ROOT = Path(__file__).resolve().parents[2]
HEXAPOD = ROOT / "tasks" / "hexapod.xml"
A_P, A_R = 5e-5, 5e-4

MOVES = (Path(__file__).parent / "test_cli_execute.py").read_text(encoding="utf-8")
MOVES = MOVES[MOVES.index('MOVES = """') + len('MOVES = """') :]
MOVES = MOVES[: MOVES.index('"""')]


EXECUTE = (sys.executable, "-m", "cell", "execute")


def execute(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    environment = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "cell", "execute", *args],
        cwd=cwd,
        env=environment,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def only_report(runs: Path) -> Path:
    (report,) = runs.glob("*/report.json")
    return report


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
    result = execute(str(core), "--yes", "--allow-nominal", cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    (path,) = (tmp_path / "runs").glob("*hexapod-core*/report.json")
    report = read_report(path)
    assert report.status == "completed"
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
        assert last.eps_p_m == task.residual.position_m
        assert last.eps_r_rad == task.residual.rotation_rad
    texts = rrd.texts("/log/tasks")
    started = [t.split()[1] for t in texts if t.startswith("▶")]
    finished = [t.split()[1] for t in texts if t.startswith("✓")]
    assert started == finished == [t.id for t in report.tasks]


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    from cell.launcher import SimCell

    with SimCell(runs_dir=tmp_path_factory.mktemp("simcell")) as cell:
        yield cell


@pytest.fixture
def fresh(sim: object) -> object:
    """The shared simulated cell, back at its seed: robot home, reflector on c2."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell
    from cell.clients.sim import SimOperator

    cell = load_cell()
    with open_session(
        deploy_config("controller"), cell_id=cell.id, name="test", connect=[sim.endpoint]
    ) as bus:
        SimOperator(bus).reset(cell.sim.seed)
    sim.reset_estop()  # a test may have left it raised (a lost robot raises it)
    time.sleep(0.3)  # the agents' views confirm the reset (150 ms)
    return sim


def _robot_still(endpoint: str) -> bool:
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell
    from cell.clients.robot import Robot
    from cell.protocol import DeviceId

    cell = load_cell()
    with open_session(
        deploy_config("controller"), cell_id=cell.id, name="test", connect=[endpoint]
    ) as bus:
        robot = Robot(bus, DeviceId("robot", cell.robot.id))
        robot.setup(10.0)
        try:
            return not robot.wait_state_after(time.monotonic(), 5.0).moving
        finally:
            robot.close()


@pytest.mark.slow
def test_a_killed_tracker_fails_the_run_stops_the_robot_and_resume_finishes(
    fresh: object, tmp_path: Path
) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [*EXECUTE, str(path), "--yes", "--allow-nominal", "--connect", sim.endpoint],
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        marker="iteration 0",
    )
    sim.kill("tracker/t1")
    out, err = process.communicate(timeout=120)
    assert process.returncode == 1, out + err
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "failed"
    failed = next(t for t in report.tasks if t.status == "failed")
    assert "tracker/t1" in failed.error
    assert _robot_still(sim.endpoint)
    with Store.open(tmp_path / "runs", create=False) as store:
        assert store.integrity_check() == "ok"
        assert "tracker/t1" in [f.device for f in store.faults(report.run_id)]
        assert all(t.status != "running" for t in store.tasks(report.run_id))
    sim.restart("tracker/t1")
    resumed = execute(
        str(path),
        "--yes",
        "--allow-nominal",
        "--connect",
        sim.endpoint,
        "--resume",
        report.run_id,
        cwd=tmp_path,
    )
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    again = read_report(only_report(tmp_path / "runs"))
    assert again.status == "completed"
    assert again.tasks[-1].residual.position_m <= A_P


@pytest.mark.slow
def test_ctrl_c_stops_the_robot_on_the_agents(fresh: object, tmp_path: Path) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [*EXECUTE, str(path), "--yes", "--allow-nominal", "--connect", sim.endpoint],
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        marker="to-b",
    )
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 1, out + err
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "aborted"
    assert _robot_still(sim.endpoint)


def test_without_agents_no_sim_and_a_dead_router_say_where_they_looked(tmp_path: Path) -> None:
    from cell.bus import free_endpoint

    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    alone = execute(str(path), "--yes", "--no-sim", cwd=tmp_path, timeout=120)
    assert alone.returncode == 1
    assert "no agents of cell 'lab' answer at tls/localhost:7447" in alone.stderr
    assert "not tried: no TLS keys for 'controller'" in alone.stderr  # nor silently plain
    assert "or tcp/127.0.0.1:7447" in alone.stderr  # a `cell sim` on this host
    nowhere = free_endpoint()
    dead = execute(str(path), "--yes", "--connect", nowhere, cwd=tmp_path, timeout=120)
    assert dead.returncode == 1
    assert "cell execute: controller: cannot open a zenoh session" in dead.stderr
    assert nowhere in dead.stderr


@pytest.mark.slow
def test_a_second_cell_execute_is_refused_at_once_naming_who_holds_the_cell(
    fresh: object, tmp_path: Path
) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    first = start_until(
        [sys.executable, "-m", "cell", "execute", str(path), "--yes", "--allow-nominal",
         "--connect", sim.endpoint, "--no-recording"],
        cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)), marker="iteration 0",
    )  # fmt: skip
    try:
        second = execute(
            str(path), "--yes", "--allow-nominal", "--connect", sim.endpoint, "--no-recording",
            "--runs-dir", str(tmp_path / "second"), cwd=tmp_path, timeout=120,
        )  # fmt: skip
        assert second.returncode == 1, second.stdout + second.stderr
        assert "the cell is held by controller/" in second.stderr
        assert f"(pid {first.pid} on " in second.stderr
        assert " since " in second.stderr
        assert not list((tmp_path / "second").glob("*/report.json"))  # nothing ran
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)


@pytest.mark.slow
def test_a_frozen_controller_is_named_as_such_and_the_robot_stops(
    fresh: object, tmp_path: Path
) -> None:
    """SIGSTOP mid-move for longer than every lease: the robot stops on its watchdog, and
    the run names the controller's freeze, not the tracker whose state looked old."""
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_until(
        [sys.executable, "-m", "cell", "execute", str(path), "--yes", "--allow-nominal",
         "--connect", sim.endpoint, "--no-recording"],
        cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)), marker="iteration 0",
    )  # fmt: skip
    process.send_signal(signal.SIGSTOP)
    time.sleep(2.1)
    process.send_signal(signal.SIGCONT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 1, out + err
    assert "Traceback" not in out + err
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status in ("failed", "aborted")
    assert "frozen" in (report.error or ""), report.error
    assert "s old" not in (report.error or "")
    with Store.open(tmp_path / "runs", create=False) as store:
        assert "frozen" in [f.code for f in store.faults(report.run_id)]
    assert _robot_still(sim.endpoint)
