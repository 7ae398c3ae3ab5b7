"""Faults of agent processes, seen from the controller side: killed, frozen, silent.

Detection bounds are "within the agent's lease plus a generous margin": the machine is
shared and loaded, and the tests assert behaviour, not timing.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator

import pytest

from cell.clients import (
    CellClients,
    DeviceDeadline,
    DeviceError,
    DeviceLost,
    DeviceRefused,
    DeviceStalled,
)
from cell.clients.robot import Robot
from cell.geometry import Pose, pose_error
from cell.launcher import SimCell
from cell.protocol import MotionResult

pytestmark = pytest.mark.slow

LEASE_S = 1.0  # deploy/*.json5
MARGIN_S = 10.0


@pytest.fixture(scope="module")
def simcell() -> Iterator[SimCell]:
    with SimCell(seed=21) as cell:
        yield cell


class Faults:
    def __init__(self, clients: CellClients) -> None:
        self.seen: list[tuple[float, DeviceError]] = []
        self._changed = threading.Condition()
        clients.on_fault(self._add)

    def _add(self, fault: DeviceError) -> None:
        with self._changed:
            self.seen.append((time.monotonic(), fault))
            self._changed.notify_all()

    def wait(self, device: str, kinds: tuple[type[DeviceError], ...], timeout_s: float) -> float:
        """When the first fault of ``kinds`` naming ``device`` arrived (monotonic)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for t, fault in self.seen:
                    if fault.device == device and isinstance(fault, kinds):
                        return t
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"no {kinds} of {device} within {timeout_s} s: {self.seen}"
                self._changed.wait(remaining)


@pytest.fixture(scope="module")
def faults(clients: CellClients) -> Faults:
    return Faults(clients)


def test_a_killed_tracker_is_lost_at_once_and_the_move_stops_short(
    simcell: SimCell, clients: CellClients, faults: Faults
) -> None:
    robot = clients.robot
    start = robot.state().T_base_flange.to_pose()
    target = Pose.from_translation([0.0, 0.3, 0.0]) @ start
    outcome: list[BaseException | object] = []

    def move() -> None:
        try:
            outcome.append(robot.move_l(target, speed_mps=0.05, timeout_s=30.0))
        except DeviceError as exc:
            outcome.append(exc)

    mover = threading.Thread(target=move)
    mover.start()
    deadline = time.monotonic() + 10.0
    while not robot.state().moving:
        assert time.monotonic() < deadline, "the robot never started moving"
        time.sleep(0.02)
    time.sleep(0.5)
    killed = time.monotonic()
    simcell.kill("tracker/t1", signal.SIGKILL)
    seen = faults.wait("tracker/t1", (DeviceLost,), LEASE_S + MARGIN_S)
    assert seen - killed < LEASE_S + MARGIN_S
    mover.join(30.0)
    [result] = outcome
    assert isinstance(result, DeviceRefused), result  # the controller side stopped it
    assert result.code == "stopped"
    deadline = time.monotonic() + 10.0
    while robot.state().moving:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    end = robot.state().T_base_flange.to_pose()
    assert pose_error(target, end).position_m > 0.05  # stopped well short of the target
    assert pose_error(start, end).position_m > 1e-3  # after it had moved
    assert not clients.tracker.present
    with pytest.raises(DeviceLost, match="tracker/t1"):
        clients.tracker.measure(samples=1)

    simcell.restart("tracker/t1")
    assert clients.tracker.wait_ok(20.0).status == "ok"
    assert clients.tracker.fault is None


def _start_move(robot: Robot, offset_m: float) -> tuple[Pose, threading.Thread, list[object]]:
    start = robot.state().T_base_flange.to_pose()
    target = Pose.from_translation([0.0, offset_m, 0.0]) @ start
    outcome: list[object] = []

    def move() -> None:
        try:
            outcome.append(robot.move_l(target, speed_mps=0.05, timeout_s=30.0))
        except DeviceError as exc:
            outcome.append(exc)

    mover = threading.Thread(target=move)
    mover.start()
    deadline = time.monotonic() + 10.0
    while not robot.state().moving:
        assert time.monotonic() < deadline, f"the robot never started moving: {outcome}"
        time.sleep(0.02)
    time.sleep(0.3)
    return target, mover, outcome


def _holds(clients: CellClients) -> list[DeviceError]:
    holds: list[DeviceError] = []
    clients.on_hold(holds.append)
    return holds


def test_a_tracker_frozen_mid_move_holds_it_at_once_and_fails_it_when_it_stays_away(
    simcell: SimCell, clients: CellClients, faults: Faults
) -> None:
    """While the robot moves, a frozen agent's stream is late after 150 ms, before the
    router drops its 500 ms lease: the motion is held (stopped) at once, and the move fails
    as stalled once the stream has stayed away for its own limit."""
    robot = clients.robot
    holds = _holds(clients)
    target, mover, outcome = _start_move(robot, -0.15)
    simcell.kill("tracker/t1", signal.SIGSTOP)
    try:
        mover.join(30.0)
        end = robot.state().T_base_flange.to_pose()
    finally:
        simcell.kill("tracker/t1", signal.SIGCONT)
    assert holds, "the motion was not held"
    assert holds[0].device == "tracker/t1"
    assert "while the robot moves" in holds[0].reason
    [result] = outcome
    assert isinstance(result, DeviceStalled), result
    assert "held and not resumed" in result.reason
    assert pose_error(target, end).position_m > 0.05  # stopped where the hold found it
    deadline = time.monotonic() + 20.0
    while clients.tracker.fault is not None:  # the stream, fresh again, clears the stall
        assert time.monotonic() < deadline, clients.tracker.fault
        time.sleep(0.05)
    assert clients.tracker.wait_ok(20.0).status == "ok"


def test_a_stream_late_for_a_moment_holds_the_move_which_then_reaches_its_target(
    simcell: SimCell, clients: CellClients, faults: Faults
) -> None:
    """A hiccup (the tracker stopped for 0.4 s: a loaded host) costs the motion a stop and
    a restart, not the run."""
    robot = clients.robot
    holds = _holds(clients)
    before = len(faults.seen)
    target, mover, outcome = _start_move(robot, 0.15)
    simcell.kill("tracker/t1", signal.SIGSTOP)
    time.sleep(0.4)
    simcell.kill("tracker/t1", signal.SIGCONT)
    mover.join(30.0)
    assert holds, "the motion was not held"
    [result] = outcome
    assert isinstance(result, MotionResult), result
    end = robot.state().T_base_flange.to_pose()
    assert pose_error(target, end).position_m < 1e-3
    assert not [f for _, f in faults.seen[before:] if f.device == "tracker/t1"]


def test_a_path_held_by_a_late_stream_fails_rather_than_going_on_from_mid_way(
    simcell: SimCell, clients: CellClients, faults: Faults
) -> None:
    """A move held by the monitor goes on to its target once the stream is back; a path
    cannot start again from where the hold stopped it (the robot must stand at its start),
    so its caller is told as much."""
    from cell.path import Line, ToolPath

    robot = clients.robot
    holds = _holds(clients)
    start = robot.state().T_base_flange.to_pose()
    end_m = (Pose.from_translation([0.0, 0.15, 0.0]) @ start).position
    path = ToolPath.constant([Line(start.position, end_m)], start.rotation_matrix)
    outcome: list[object] = []

    def follow() -> None:
        try:
            outcome.append(robot.move_path(path, Pose.identity(), speed_mps=0.05))
        except DeviceError as exc:
            outcome.append(exc)

    mover = threading.Thread(target=follow)
    mover.start()
    deadline = time.monotonic() + 10.0
    while not robot.state().moving:
        assert time.monotonic() < deadline, f"the robot never started its path: {outcome}"
        time.sleep(0.02)
    time.sleep(0.3)
    simcell.kill("tracker/t1", signal.SIGSTOP)
    time.sleep(0.4)
    simcell.kill("tracker/t1", signal.SIGCONT)
    mover.join(30.0)
    assert holds, "the path was not held"
    [result] = outcome
    assert isinstance(result, DeviceStalled), result
    assert "does not go on from there" in result.reason
    assert clients.tracker.wait_ok(20.0).status == "ok"


def test_a_frozen_robot_is_noticed_within_its_lease_and_silence_is_a_deadline(
    simcell: SimCell, clients: CellClients, faults: Faults
) -> None:
    robot = clients.robot
    robot.state()
    frozen = time.monotonic()
    simcell.kill("robot/r1", signal.SIGSTOP)
    try:  # silent, or already gone: its lease (150 ms) may run out before the deadline
        with pytest.raises((DeviceDeadline, DeviceLost), match="robot/r1"):
            robot.set_tool("tool0", Pose.identity(), timeout_s=0.3)
        seen = faults.wait("robot/r1", (DeviceLost, DeviceStalled), LEASE_S + MARGIN_S)
        assert seen - frozen < LEASE_S + MARGIN_S
        with pytest.raises((DeviceLost, DeviceStalled), match="robot/r1"):
            robot.state()
    finally:
        simcell.kill("robot/r1", signal.SIGCONT)
