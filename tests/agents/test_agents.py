"""The agents in this process, on loopback through an in-process router with its own port.

Every agent runs as it would in its own process (its own session, its sim driver); the
controller side uses `cell.clients` on a session of its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from inprocess import InProcessCell

from cell import protocol as p
from cell.bench.fidelity.clamping import MISALIGNMENT
from cell.bus import Bus, deploy_config, open_session
from cell.celldesc import load_cell
from cell.clients import BeamBroken, CellClients, DeviceRefused
from cell.geometry import Pose, pose_error
from cell.simtruth import TruthMonitor
from cell.uncertainty import LTD800
from devices.agent import Agent
from devices.process import build_agent, default_id
from devices.sim.world import READY_T_BASE_FLANGE

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cell_agents() -> Iterator[tuple[str, dict[str, Agent]]]:
    with InProcessCell(load_cell()) as cell:
        yield cell.endpoint, cell.agents


@pytest.fixture(scope="module")
def bus(cell_agents: tuple[str, dict[str, Agent]]) -> Iterator[Bus]:
    endpoint, _ = cell_agents
    with open_session(
        deploy_config("controller"), cell_id="lab", name="controller", connect=[endpoint]
    ) as bus:
        yield bus


@pytest.fixture(scope="module")
def clients(bus: Bus) -> Iterator[CellClients]:
    clients = CellClients.connect(bus, load_cell(), timeout_s=30.0)
    yield clients
    clients.close()


@pytest.fixture
def fresh(clients: CellClients) -> CellClients:
    assert clients.sim is not None
    clients.sim.reset(1)
    clients.tracker.wait_ok(15.0)
    return clients


def count(bus: Bus, key: str, model: type[p.Message], seconds: float) -> list[p.Message]:
    queue = bus.queue(key, model)
    time.sleep(seconds)
    samples = queue.drain()
    queue.close()
    return samples


def wait_until(condition: Callable[[], object], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout_s} s"
        time.sleep(0.02)


# -- tracker --------------------------------------------------------------------------------


def test_a_measurement_takes_only_samples_after_the_request(fresh: CellClients) -> None:
    before = time.monotonic()
    measurement = fresh.tracker.measure(samples=20)
    assert measurement.n == 20
    assert measurement.n_rejected == 0
    assert measurement.t_first_s is not None
    assert measurement.t_first_s > before
    window = fresh.tracker.measure(window_s=0.3, min_samples=10)
    assert 10 <= window.n <= 32  # 100 Hz
    assert window.t_last_s - window.t_first_s <= 0.3
    assert window.std_position_m < 30e-6  # LTD800 repeatability at 4 m


def test_a_stopped_tracker_says_so_and_measures_nothing(fresh: CellClients) -> None:
    tracker = fresh.tracker
    tracker.stop()
    try:
        wait_until(lambda: tracker.latest().status == "stopped")
        with pytest.raises(BeamBroken) as broken:
            tracker.measure(samples=3, timeout_s=1.0)
        assert broken.value.code == "stopped"
    finally:
        tracker.start()
    assert tracker.wait_ok(5.0).status == "ok"


def test_an_unknown_target_is_refused_naming_the_known_ones(fresh: CellClients) -> None:
    with pytest.raises(DeviceRefused, match=r"no reflector 'smr-9'; targets: reflector, smr") as no:
        fresh.tracker.select_target("smr-9")
    assert no.value.code == "no_target"


def test_the_reflector_moves_with_the_operator_and_the_beam_reacquires(
    fresh: CellClients,
) -> None:
    assert fresh.sim is not None
    fresh.sim.mount_reflector("reflector", "hexapod-1")

    def on_the_hexapod() -> bool:  # a sample from before the move may still be the latest
        sample = fresh.tracker.wait_ok(15.0)
        assert sample.T_world_reflector is not None
        where = sample.T_world_reflector.position_m
        return bool(np.linalg.norm(np.subtract(where, (4.0, 0.35, -0.3))) < 0.1)

    wait_until(on_the_hexapod, 15.0)
    with pytest.raises(DeviceRefused, match="places: c1, c2, chuck") as refused:
        fresh.sim.mount_reflector("reflector", "tripod-9")
    assert refused.value.device == "tracker/t1"


# -- robot ----------------------------------------------------------------------------------


def test_the_tracker_states_its_uncertainty_model(fresh: CellClients) -> None:
    """The simulated LTD800 states the model it samples, which is the cell's LTD800."""
    stated = fresh.tracker.uncertainty_model(timeout_s=5.0)
    assert stated.model_dump(exclude={"source"}) == LTD800.model_dump(exclude={"source"})
    assert "simulated LTD800" in stated.source


def test_the_robot_starts_at_the_ready_pose_and_reports_faster_while_moving(
    bus: Bus, fresh: CellClients
) -> None:
    robot = fresh.robot
    state = robot.state()
    assert pose_error(state.T_base_flange.to_pose(), READY_T_BASE_FLANGE).position_m < 1e-3
    key = bus.keys.state(robot.device)
    at_rest = count(bus, key, p.RobotState, 1.0)
    assert all(not s.moving and s.settled for s in at_rest)
    target = Pose.from_translation([0.0, 0.0, 0.1]) @ state.T_base_flange.to_pose()
    queue = bus.queue(key, p.RobotState)
    result = robot.move_l(target, speed_mps=0.05)
    moving = [s for s in queue.drain() if s.moving]
    queue.close()
    per_second_moving = len(moving) / result.duration_s
    assert per_second_moving > 3 * len(at_rest)  # 250 Hz moving, 10 Hz at rest
    assert pose_error(result.T_base_flange.to_pose(), target).position_m < 1e-4


@pytest.mark.parametrize(
    ("position", "code"),
    [((0.3, 0.0, 2.4), "unreachable"), ((-1.0, 0.2, 1.0), "joint_limit")],
)
def test_a_target_out_of_reach_or_limits_is_refused_before_moving(
    fresh: CellClients, position: tuple[float, float, float], code: str
) -> None:
    with pytest.raises(DeviceRefused) as refused:
        fresh.robot.move_j(Pose.from_quat(position, [0.0, 1.0, 0.0, 0.0]), speed_mps=0.5)
    assert refused.value.code == code
    assert not fresh.robot.state().moving


def test_a_stop_command_ends_the_move_short_with_its_reason(fresh: CellClients) -> None:
    import threading

    robot = fresh.robot
    start = robot.state().T_base_flange.to_pose()
    target = Pose.from_translation([0.0, 0.25, 0.0]) @ start
    errors: list[Exception] = []

    def move() -> None:
        try:
            robot.move_l(target, speed_mps=0.05)
        except DeviceRefused as exc:
            errors.append(exc)

    mover = threading.Thread(target=move)
    mover.start()
    wait_until(lambda: robot.state().moving)
    time.sleep(0.3)
    robot.stop()
    mover.join(10.0)
    [error] = errors
    assert error.code == "stopped"
    assert "by a stop command" in error.reason
    wait_until(lambda: not robot.state().moving)
    end = robot.state().T_base_flange.to_pose()
    assert pose_error(end, target).position_m > 0.1
    robot.stop()  # a robot standing still is left alone, no error


def test_soft_servo_is_reported(fresh: CellClients) -> None:
    fresh.robot.soft_servo(True)
    wait_until(lambda: fresh.robot.state().soft_servo)
    fresh.robot.soft_servo(False)
    wait_until(lambda: not fresh.robot.state().soft_servo)


@pytest.mark.parametrize("soft", [False, True], ids=["stiff", "soft-servo"])
def test_clamping_a_locked_module_across_agents(fresh: CellClients, bus: Bus, soft: bool) -> None:
    """The robot and module agents each own their side of the contact: the module publishes
    its contact law, the robot solves it with its compliance each tick. Clamped 0.5 mm /
    1.9 mrad off a locked hexapod's Capto the contact settles, stiff and under soft servo,
    and under soft servo the robot, not the module, gives way (as in one process:
    tests/sim/test_clamp_fidelity.py)."""
    truth = TruthMonitor(bus)
    module_truth = bus.latest(
        bus.keys.sim_state(p.DeviceId("module", "hexapod-1")), p.SimModuleTruth
    )
    try:
        robot, plc = fresh.robot, fresh.plc
        plc.release_chuck()
        time.sleep(0.6)
        seat_wanted = truth.pose("hexapod-1.capto") @ MISALIGNMENT
        for _ in range(4):  # align the open chuck's seat by the truth
            time.sleep(0.3)
            seat, flange = truth.pose("chuck.capto"), truth.pose("flange")
            correction = flange.inv() @ seat_wanted @ seat.inv() @ flange
            here = robot.state().T_base_flange.to_pose()
            robot.move_l(here @ correction, speed_mps=0.05, timeout_s=30.0)
        if soft:
            robot.soft_servo(True)
        plc.clamp_chuck()
        plc.wait_input("docked.hexapod-1", True, timeout_s=5.0)
        time.sleep(2.0)
        first = module_truth.latest()
        time.sleep(0.5)
        last = module_truth.latest()
        assert first is not None
        assert last is not None
        assert last.locked
        assert robot.state().fault is None
        force = np.linalg.norm(last.force_N)
        assert np.linalg.norm(np.subtract(last.force_N, first.force_N)) < 0.01 * force
        if soft:  # the robot gives way: the module is pushed by µm, not a third of the offset
            assert last.wind_up_m < 25e-6
            assert force < 50.0
        else:
            assert 120e-6 < last.wind_up_m < 260e-6
            assert force > 200.0
    finally:
        module_truth.close()
        truth.close()


def test_set_tool_names_the_active_tool(fresh: CellClients) -> None:
    fresh.robot.set_tool("drill", Pose.from_translation([0.0, 0.0, 0.38]), mass_kg=6.0)
    wait_until(lambda: fresh.robot.state().tool == "drill")


# -- plc and modules --------------------------------------------------------------------------


def test_an_output_the_plc_does_not_have_is_a_bad_request(fresh: CellClients) -> None:
    with pytest.raises(DeviceRefused, match="no output 'laser'; outputs: chuck_release") as bad:
        fresh.plc.set_outputs(laser=True)
    assert bad.value.code == "bad_request"


def test_the_feed_interlock_names_what_is_missing(fresh: CellClients) -> None:
    with pytest.raises(DeviceRefused, match="spindle is off") as refused:
        fresh.plc.feed(True)
    assert refused.value.code == "interlock"
    fresh.plc.spindle(True)
    with pytest.raises(DeviceRefused, match=r"needs 1\.0 s to reach speed|no pre-pressure"):
        fresh.plc.feed(True)
    fresh.plc.spindle(False)


def test_modules_report_locked_and_undocked(fresh: CellClients) -> None:
    for module_id, module in fresh.modules.items():
        state = module.state()
        assert (state.id, state.locked, state.docked) == (module_id, True, False)
    assert fresh.plc.image().inputs["locked.pogo-1"] is True


def test_the_drill_goes_into_the_chuck_as_the_operator_puts_it(fresh: CellClients) -> None:
    assert fresh.sim is not None
    fresh.sim.mount_tool("drill")
    wait_until(lambda: fresh.plc.image().inputs["chuck_clamped"])
    with pytest.raises(DeviceRefused, match="the chuck holds drill") as refused:
        fresh.sim.mount_tool("drill")
    assert refused.value.device == "robot/r1"
    fresh.sim.mount_tool(None)
    wait_until(lambda: not fresh.plc.image().inputs["chuck_clamped"])


# -- the agent runtime ------------------------------------------------------------------------


def test_a_failed_driver_ends_its_agent(cell_agents: tuple[str, dict[str, Agent]]) -> None:
    endpoint, _ = cell_agents
    cell = load_cell()
    with open_session(
        deploy_config("module"), cell_id=cell.id, name="module/pogo-1", connect=[endpoint]
    ) as bus:
        agent = build_agent(bus, "module", "pogo-1", cell, "sim")
        agent.driver_event("fault", "pogo-1 body failed: RuntimeError: test")
        assert agent.failed.is_set()
        assert "RuntimeError" in agent.failure


def test_default_ids_come_from_the_cell_description() -> None:
    cell = load_cell()
    assert [default_id(kind, cell) for kind in ("tracker", "robot", "plc")] == ["t1", "r1", "p1"]
    with pytest.raises(ValueError, match="needs --id: one of the cell's modules"):
        default_id("module", cell)
    with pytest.raises(ValueError, match="unknown driver 'ads'"):
        build_agent(None, "robot", "r1", cell, "ads")  # type: ignore[arg-type]


def test_the_robot_stops_when_its_lease_holder_vanishes(
    cell_agents: tuple[str, dict[str, Agent]], fresh: CellClients
) -> None:
    import threading

    endpoint, _ = cell_agents
    robot = fresh.robot
    start = robot.state().T_base_flange.to_pose()
    errors: list[Exception] = []
    robot.release_lease()
    try:
        with open_session(
            deploy_config("controller"), cell_id="lab", name="controller/other",
            connect=[endpoint],
        ) as other:  # fmt: skip
            holder = CellClients.connect(other, load_cell(), stop_robot_on_fault=False)

            target = Pose.from_translation([0.0, 0.25, 0.0]) @ start

            def move() -> None:
                try:
                    holder.robot.move_l(target, speed_mps=0.05)
                except Exception as exc:  # its session closes under it
                    errors.append(exc)

            mover = threading.Thread(target=move)
            mover.start()
            wait_until(lambda: robot.state().moving)
        mover.join(15.0)  # the holder's session closed: its token is gone
        wait_until(lambda: not robot.state().moving)
        end = robot.state().T_base_flange.to_pose()
        assert pose_error(end, target).position_m > 0.1  # stopped well short
    finally:
        assert fresh.holder is not None
        wait_until(lambda: fresh.robot.present)
        fresh.robot.take_lease(fresh.holder)
