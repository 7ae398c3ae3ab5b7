"""The fault monitor's motion limit: a device late alone is held to it, every stream late
at once is this controller's own side (its input flooded, its host starved)."""

from __future__ import annotations

from dataclasses import dataclass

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
