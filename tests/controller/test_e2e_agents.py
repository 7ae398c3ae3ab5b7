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
from tests.controller.harness import start_until

ROOT = Path(__file__).resolve().parents[2]
HEXAPOD = ROOT / "tasks" / "hexapod.xml"
A_P, A_R = 5e-5, 5e-4

MOVES = (Path(__file__).parent / "test_cli_execute.py").read_text(encoding="utf-8")
MOVES = MOVES[MOVES.index('MOVES = """') + len('MOVES = """') :]
MOVES = MOVES[: MOVES.index('"""')]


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


@pytest.mark.slow
def test_a_fresh_clone_runs_the_hexapod_file_on_a_simulated_cell_it_starts(
    tmp_path: Path,
) -> None:
    result = execute(str(HEXAPOD), "--yes", cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "starting the simulated cell here" in result.stdout
    assert "plain TCP on loopback: no TLS and no access control" in result.stdout  # says so
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "completed"
    for task in report.tasks:
        assert task.status == "completed"
        if task.type in ("dock", "adjust"):
            assert task.residual is not None
            assert task.residual.position_m <= A_P
            assert task.residual.rotation_rad <= A_R
            assert task.truth_residual is not None
            assert task.truth_loop_residual is not None
    with Store.open(tmp_path / "runs") as store:  # the tracker re-locking is waited for
        assert store.faults(report.run_id) == []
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
        [sys.executable, "-m", "cell", "execute", str(path), "--yes", "--connect", sim.endpoint],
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
        str(path), "--yes", "--connect", sim.endpoint, "--resume", report.run_id, cwd=tmp_path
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
        [sys.executable, "-m", "cell", "execute", str(path), "--yes", "--connect", sim.endpoint],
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
        connect = ("--cell", str(machining), "--connect", sim.endpoint, "--no-recording")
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
