"""The fault monitor's motion limit: a device late alone is held to it, every stream late
at once is this controller's own side (its input flooded, its host starved)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from cell.clients import DeviceLost
from cell.clients.cell import FRESH_S, CellClients


@dataclass(eq=False)
class _Stream:
    age: float | None
    in_motion: bool = False

    def state_age_s(self) -> float | None:
        return self.age


def _monitor(moving: bool, tracker: float, robot: float, plc: float) -> CellClients:
    clients = CellClients.__new__(CellClients)
    clients.tracker = _Stream(tracker)  # type: ignore[assignment]
    clients.robot = _Stream(robot, in_motion=moving)  # type: ignore[assignment]
    clients.plc = _Stream(plc)  # type: ignore[assignment]
    clients.modules = {}
    return clients


def test_at_rest_no_stream_is_held_to_the_motion_limit() -> None:
    assert _monitor(False, 0.01, 0.3, 0.01)._tight_limits() == []


def test_while_moving_a_device_late_alone_is_held_to_it() -> None:
    clients = _monitor(True, 0.01, 0.3, 0.02)
    assert clients.robot in clients._tight_limits()
    assert clients.plc in clients._tight_limits()


def test_every_stream_late_at_once_is_not_a_device_frozen() -> None:
    late = FRESH_S * 1.5
    assert _monitor(True, late, late * 2, late * 3)._tight_limits() == []


class _Robot:
    name = "robot/r1"
    present = True

    def __init__(self, told: list[str]) -> None:
        self.told = told

    def stop(self, timeout_s: float) -> None:
        self.told.append("stop")


def _dispatching(told: list[str]) -> CellClients:
    clients = CellClients.__new__(CellClients)
    clients.robot = _Robot(told)  # type: ignore[assignment]
    clients._pending = deque()
    clients._stop_robot_on_fault = True
    clients._listeners = [lambda fault: told.append(f"heard {fault.device}")]
    return clients


def test_a_fault_is_heard_before_the_stop_it_causes_ends_a_motion() -> None:
    """The stop ends the running move at once; the run must know why by then, or the task
    fails with 'stopped by a stop command' instead of naming the lost device."""
    told: list[str] = []
    _dispatching(told)._dispatch(DeviceLost("tracker/t1", "lost", "its token vanished"))
    assert told == ["heard tracker/t1", "stop"]


def test_a_lost_robot_is_stopped_through_the_plc_before_anyone_is_told() -> None:
    told: list[str] = []
    clients = _dispatching(told)
    clients._estop_through_plc = lambda fault: told.append("estop")  # type: ignore[method-assign]
    clients._dispatch(DeviceLost("robot/r1", "lost", "its token vanished"))
    assert told == ["estop", "heard robot/r1"]
