"""The simulated cell as processes (`cell.launcher.SimCell`), driven through `cell.clients`.

One cell serves the whole module; each test starts from a ``reset`` to its own seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from compensated_move import compensated_move

from cell.bus import Bus, deploy_config, open_session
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
from cell.simtruth import TruthMonitor
from devices.sim.truth import resolve_truth, with_seed

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def simcell() -> Iterator[SimCell]:
    with SimCell(seed=3) as cell:
        yield cell


@pytest.fixture(scope="module")
def bus(simcell: SimCell) -> Iterator[Bus]:
    with open_session(
        deploy_config("controller"), cell_id=simcell.cell.id, name="controller",
        connect=[simcell.endpoint],
    ) as bus:  # fmt: skip
        yield bus


@pytest.fixture(scope="module")
def clients(simcell: SimCell, bus: Bus) -> Iterator[CellClients]:
    clients = CellClients.connect(bus, simcell.cell, timeout_s=30.0)
    yield clients
    clients.close()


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
    clients: CellClients, faults: list[DeviceError]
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
        plc.clear_estop()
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
            robot.move_l(command, speed_mps=0.01)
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
