"""``cell execute`` against the simulated cell's agents as processes (`cell.launcher.SimCell`).

The tests share the package's simulated cell, reset to its seed before each, and connect to
it as a controller connects to a plant's router. (A fresh clone's README command, which
starts a simulated cell itself, is in tests/controller/test_e2e_agents.py.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell.launcher import SimCell
from cell.report import read_report
from cell.store import Store
from tests.controller.harness import MOVES, execute, only_report, start_until

ROOT = Path(__file__).resolve().parents[2]
A_P = 5e-5


@pytest.fixture
def fresh(simcell: SimCell) -> SimCell:
    """The shared simulated cell, back at its seed: robot home, reflector on c2."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell
    from cell.clients.sim import SimOperator

    cell = load_cell()
    with open_session(
        deploy_config("controller"), cell_id=cell.id, name="test", connect=[simcell.endpoint]
    ) as bus:
        SimOperator(bus).reset(cell.sim.seed)
    return simcell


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


def start_execute(path: Path, sim: SimCell, marker: str, *args: str) -> subprocess.Popen[str]:
    """``cell execute`` on the simulated cell, read up to the line holding ``marker``."""
    command = [sys.executable, "-m", "cell", "execute", str(path), "--yes", *args]
    return start_until(
        [*command, "--connect", sim.endpoint],
        cwd=path.parent,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        marker=marker,
    )


@pytest.mark.slow
def test_a_killed_tracker_fails_the_run_stops_the_robot_and_resume_finishes(
    fresh: SimCell, tmp_path: Path
) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_execute(path, sim, marker="iteration 0")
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
def test_ctrl_c_stops_the_robot_on_the_agents(fresh: SimCell, tmp_path: Path) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_execute(path, sim, marker="to-b")
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 1, out + err
    report = read_report(only_report(tmp_path / "runs"))
    assert report.status == "aborted"
    assert _robot_still(sim.endpoint)


@pytest.mark.slow
def test_serve_prints_the_viewer_url_and_keeps_serving_after_the_run_until_ctrl_c(
    fresh: SimCell, tmp_path: Path
) -> None:
    import urllib.request

    from cell.bus import free_endpoint

    sim = fresh
    path = tmp_path / "message.xml"  # a run that moves nothing: the viewer is what is tested
    path.write_text(
        '<tasks xmlns="urn:cell:tasks:1" version="1"><sequence>\n'
        '  <message id="look"><text>Look at the viewer.</text></message>\n'
        "</sequence></tasks>\n"
    )
    web_port, grpc_port = (int(free_endpoint().rsplit(":", 1)[1]) for _ in range(2))
    ports = ("--web-port", str(web_port), "--grpc-port", str(grpc_port))
    process = start_execute(path, sim, "web viewer at", "--serve", *ports)
    assert process.stdout is not None
    for line in process.stdout:  # the run ends; the viewer stays up
        if "keeps serving" in line:
            break
    assert process.poll() is None
    with urllib.request.urlopen(f"http://localhost:{web_port}/", timeout=10) as page:
        assert page.status == 200
    assert read_report(only_report(tmp_path / "runs")).status == "completed"
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, out + err
    report = read_report(only_report(tmp_path / "runs"))
    assert (tmp_path / "runs" / report.run_id / "recording.rrd").stat().st_size > 0
