"""The simulated cell as processes (`cell.launcher.SimCell`), driven through `cell.clients`
and through ``cell execute`` as a controller on a plant's router.

One cell serves the whole module; each test starts from a ``reset`` to its own seed. (A
fresh clone's README command, which starts a simulated cell itself, is in
tests/controller/test_e2e_agents.py.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from compensated_move import compensated_move

from cell.bus import Bus
from cell.clients import (
    BeamBroken,
    CellClients,
    DeviceDeadline,
    DeviceError,
    DeviceRefused,
    EStopActive,
)
from cell.geometry import Pose, pose_error
from cell.launcher import SimCell, agents_reachable, cell_devices
from cell.protocol import DeviceId
from cell.report import read_report
from cell.simtruth import TruthMonitor
from cell.store import Store
from devices.sim.truth import resolve_truth, with_seed
from tests.controller.harness import MOVES, execute, only_report, start_until

ROOT = Path(__file__).resolve().parents[2]
A_P = 5e-5

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def simcell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimCell]:
    """The module's cell, with the description's seed: an agent restarted after a kill
    (`SimCell.restart`) comes back with that seed, so a test that restarts one resets the
    cell to it first."""
    with SimCell(runs_dir=tmp_path_factory.mktemp("simcell")) as cell:
        yield cell


@pytest.fixture(scope="module")
def truth(bus: Bus) -> Iterator[TruthMonitor]:
    monitor = TruthMonitor(bus)
    yield monitor
    monitor.close()


@pytest.fixture
def faults(clients: CellClients) -> list[DeviceError]:
    seen: list[DeviceError] = []
    clients.on_fault(seen.append)
    return seen


def wait_until(condition: Callable[[], object], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s"
        time.sleep(0.02)


def reset(clients: CellClients, seed: int) -> None:
    assert clients.sim is not None
    clients.sim.reset(seed)
    clients.tracker.wait_ok(15.0)
    wait_until(lambda: not clients.plc.estop_status().active)


def test_every_agent_is_a_process_started_from_the_deploy_configs(simcell: SimCell) -> None:
    names = {str(d) for d in cell_devices(simcell.cell)}
    assert set(simcell.processes) == {"router", *names}
    for name, process in simcell.processes.items():
        assert process.poll() is None, name
        assert "deploy" in " ".join(process.args), name  # type: ignore[arg-type]
    assert simcell.startup_s is not None
    assert agents_reachable(simcell.endpoint, simcell.cell.id, 5.0)
    assert not agents_reachable(simcell.endpoint, "another-cell", 2.0)


def test_the_cell_is_found_simulated_and_resets_every_agent(clients: CellClients) -> None:
    assert clients.sim is not None
    done = clients.sim.reset(4)
    assert done == sorted(str(d) for d in cell_devices(clients.cell))


def test_a_compensated_move_converges_as_measured(
    simcell: SimCell, clients: CellClients, truth: TruthMonitor
) -> None:
    reset(clients, 5)
    result = compensated_move(clients, simcell.cell)
    assert result.status == "converged", result.reason
    assert result.eps_p_m <= 50e-6
    assert result.eps_r_rad <= 5e-4
    # Simulation truth: the reflector stands where the tracker says, within its accuracy.
    measured = clients.tracker.measure(window_s=0.5, min_samples=20)
    true_reflector = truth.pose("reflector")
    assert pose_error(true_reflector, measured.pose()).position_m < 150e-6


def test_an_interlock_refusal_reads_as_the_interlock(clients: CellClients) -> None:
    reset(clients, 6)
    with pytest.raises(DeviceRefused) as refused:
        clients.plc.unlock("hexapod-1")
    error = refused.value
    assert error.device == "plc/p1"
    assert error.code == "interlock"
    assert "unlock.hexapod-1" in error.reason
    assert "not on hexapod-1; dock it first" in str(error)


def test_an_unreachable_target_is_refused_before_anything_moves(clients: CellClients) -> None:
    reset(clients, 6)
    far = Pose.from_quat([3.5, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0])
    with pytest.raises(DeviceRefused) as refused:
        clients.robot.move_l(far, speed_mps=0.1)
    assert refused.value.code == "unreachable"
    assert not clients.robot.state().moving


def test_a_late_reply_is_a_deadline_and_the_robot_stops_short(clients: CellClients) -> None:
    reset(clients, 7)
    start = clients.robot.state().T_base_flange.to_pose()
    target = Pose.from_translation([0.0, 0.2, 0.0]) @ start
    with pytest.raises(DeviceDeadline, match="robot/r1"):
        clients.robot.move_l(target, speed_mps=0.05, timeout_s=0.5)
    # Nobody waits for the motion any more: the agent stops it on the path.
    deadline = time.monotonic() + 10.0
    while clients.robot.state().moving and time.monotonic() < deadline:
        time.sleep(0.05)
    state = clients.robot.state()
    assert not state.moving
    travelled = pose_error(start, state.T_base_flange.to_pose()).position_m
    assert 1e-3 < travelled < 0.15


def test_a_beam_break_is_a_status_and_the_tracker_reacquires(clients: CellClients) -> None:
    reset(clients, 8)
    assert clients.sim is not None
    clients.sim.break_beam(duration_s=0.5)
    with pytest.raises(BeamBroken) as broken:
        clients.tracker.measure(samples=5, timeout_s=0.4)
    assert broken.value.code in ("beam_broken", "acquiring")
    sample = clients.tracker.latest()
    assert sample is not None
    assert sample.status != "ok"
    assert sample.T_world_reflector is None  # never stale data
    assert clients.tracker.wait_ok(15.0).status == "ok"


def test_the_e_stop_stops_motion_drops_outputs_and_is_reported(
    simcell: SimCell, clients: CellClients, faults: list[DeviceError]
) -> None:
    reset(clients, 9)
    plc = clients.plc
    assert plc.set_outputs(spindle_on=True).outputs["spindle_on"]
    start = clients.robot.state().T_base_flange.to_pose()
    try:
        assert plc.raise_estop("test", source="controller").active
        wait_until(lambda: any(isinstance(f, EStopActive) for f in faults))
        wait_until(lambda: plc.image().estop)
        assert not any(plc.image().outputs.values())
        estop = plc.estop()
        assert estop is not None
        assert (estop.active, estop.source) == (True, "controller")
        with pytest.raises(DeviceRefused) as refused:
            clients.robot.move_l(Pose.from_translation([0, 0, 0.01]) @ start, speed_mps=0.05)
        assert refused.value.code == "estop"
    finally:
        simcell.reset_estop()  # at the PLC's panel: no bus client may clear it
    wait_until(lambda: not plc.image().estop)
    assert not plc.image().outputs["spindle_on"]  # clearing energises nothing


def test_docking_drags_a_module_across_agents(
    simcell: SimCell, clients: CellClients, truth: TruthMonitor
) -> None:
    """Release, seat the chuck on hexapod-1's true Capto, clamp, unlock, drag 2 mm, lock."""
    reset(clients, 10)
    cell_truth = resolve_truth(with_seed(simcell.cell, 10))
    capto = truth.pose("hexapod-1.capto")
    assert pose_error(capto, cell_truth.T_world_module_capto["hexapod-1"]).position_m < 1e-6

    def flange_for(T_world_capto: Pose, standoff_m: float) -> Pose:
        return (
            cell_truth.T_world_base.inv()
            @ T_world_capto
            @ cell_truth.T_chuck_capto.inv()
            @ cell_truth.T_flange_mount["chuck"].inv()
            @ Pose.from_translation([0.0, 0.0, -standoff_m])
        )

    def seat_on(T_world_capto: Pose) -> Pose:
        """Seat the open chuck on a Capto, correcting the robot's own error with the truth
        (S = B·L⁻¹·R with the true seat as L): the Capto centres only 2 mm."""
        command = flange_for(T_world_capto, 0.0)
        for _ in range(4):
            robot.move_l(command, speed_mps=0.05)
            seat = truth.pose("chuck.capto")
            if pose_error(T_world_capto, seat).position_m < 0.1e-3:
                return command
            base = cell_truth.T_world_base
            command = base.inv() @ T_world_capto @ seat.inv() @ base @ command
        raise AssertionError(f"the chuck did not seat: {pose_error(T_world_capto, seat)}")

    robot, plc = clients.robot, clients.plc
    plc.release_chuck()
    robot.move_j(flange_for(capto, 0.1), speed_mps=0.5)
    seated = seat_on(capto)
    plc.clamp_chuck()
    plc.wait_input("docked.hexapod-1", True, 3.0)
    plc.wait_input("chuck_clamped", True, 3.0)
    wait_until(lambda: clients.modules["hexapod-1"].state().docked)
    plc.unlock("hexapod-1")
    plc.wait_input("locked.hexapod-1", False, 3.0)
    with pytest.raises(DeviceRefused, match="docked and unlocked"):
        plc.release_chuck()
    base = cell_truth.T_world_base
    drag = Pose.from_translation([0.0, 0.002, 0.0])  # 2 mm along world y
    robot.move_l(base.inv() @ drag @ base @ seated, speed_mps=0.002)
    time.sleep(0.3)
    moved = truth.pose("hexapod-1.capto")
    shift = moved.position - capto.position
    # The module came along through its friction; the robot gives a little under the load.
    assert 1.5e-3 < shift[1] < 2.05e-3, shift
    assert np.linalg.norm(shift[[0, 2]]) < 0.2e-3, shift
    plc.lock("hexapod-1")
    plc.wait_input("locked.hexapod-1", True, 3.0)
    plc.release_chuck()
    plc.wait_input("docked.hexapod-1", False, 3.0)
    robot.move_l(flange_for(truth.pose("hexapod-1.capto"), 0.1), speed_mps=0.05)
    released = truth.pose("hexapod-1.capto")
    assert pose_error(released, moved).position_m < 0.1e-3  # spring-back of tens of µm


# -- cell execute on the running cell ------------------------------------------------------------
@pytest.fixture
def fresh(simcell: SimCell, clients: CellClients) -> Iterator[SimCell]:
    """The shared simulated cell, back at its seed (robot home, reflector on c2), its lease
    given back by this module's controller for the run of ``cell execute``, and taken again."""
    from cell.bus import deploy_config, open_session
    from cell.celldesc import load_cell
    from cell.clients.sim import SimOperator

    cell = load_cell()
    with open_session(
        deploy_config("controller"), cell_id=cell.id, name="test", connect=[simcell.endpoint]
    ) as bus:
        SimOperator(bus).reset(cell.sim.seed)
    simcell.reset_estop()  # a test may have left it raised (a lost robot raises it)
    time.sleep(0.3)  # the agents' views confirm the reset (150 ms)
    clients.robot.release_lease()
    try:
        yield simcell
    finally:
        holder = clients.holder
        assert holder is not None
        wait_until(lambda: _retake(clients, holder), 30.0)


def _retake(clients: CellClients, holder: DeviceId) -> bool:
    """The module's controller takes the lease again once cell execute's has gone."""
    try:
        clients.robot.take_lease(holder)
    except DeviceError:
        return False
    return True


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
    command = [sys.executable, "-m", "cell", "execute", str(path), "--yes", "--allow-nominal"]
    command += args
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


@pytest.mark.slow
def test_a_second_cell_execute_is_refused_at_once_naming_who_holds_the_cell(
    fresh: SimCell, tmp_path: Path
) -> None:
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    first = start_execute(path, sim, "iteration 0", "--no-recording")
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
    fresh: SimCell, tmp_path: Path
) -> None:
    """SIGSTOP mid-move for longer than every lease: the robot stops on its watchdog, and
    the run names the controller's freeze, not the tracker whose state looked old."""
    sim = fresh
    path = tmp_path / "moves.xml"
    path.write_text(MOVES)
    process = start_execute(path, sim, "iteration 0", "--no-recording")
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
