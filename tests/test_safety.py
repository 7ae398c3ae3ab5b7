"""The cell's safety rules as pure state machines: the e-stop view and the cell's lease."""

from __future__ import annotations

import pytest

from cell.protocol import EStop
from cell.safety.estop import CONFIRM_S, HEARTBEAT_PERIOD_S, HEARTBEAT_TIMEOUT_S, EStopView
from cell.safety.lease import CellLease, LeaseHeld, LeaseRefused

PLC = "plc/p1"


def beat(view: EStopView, t0: float, t1: float, *, active: bool, resets: int, session: str = "s1"):
    """The PLC's heartbeat from t0 to t1; returns the time after the last one."""
    t, seq = t0, 0
    while t <= t1:
        view.message(EStop(active=active, source=PLC, seq=seq, session=session, resets=resets), t)
        t, seq = t + HEARTBEAT_PERIOD_S, seq + 1
    return t


def test_the_estop_is_active_until_the_plcs_heartbeat_confirms_a_reset() -> None:
    view = EStopView(0.0)
    assert view.status(0.0).cause == "heartbeat"
    t = beat(view, 0.0, 0.05, active=False, resets=1)
    assert view.status(t).cause == "unconfirmed"
    t = beat(view, t, CONFIRM_S + 0.1, active=False, resets=1)
    assert not view.status(t).active


def test_a_missing_heartbeat_is_an_active_estop_and_its_return_clears_it() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 1.0, active=False, resets=1)
    assert not view.status(t).active
    silent = t + HEARTBEAT_TIMEOUT_S + 0.01
    status = view.status(silent)
    assert (status.active, status.cause) == (True, "heartbeat")
    assert "no e-stop heartbeat from the PLC for" in status.describe()
    t = beat(view, silent, silent + CONFIRM_S + 0.05, active=False, resets=1)
    assert not view.status(t).active  # a partition healed: not latched, nothing restarts


def test_a_raised_estop_holds_while_the_plc_says_so_and_its_reset_clears() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 0.5, active=False, resets=1)
    t = beat(view, t, t + 1.0, active=True, resets=1)
    assert view.status(t).describe() == f"raised by {PLC}"
    t = beat(view, t, t + 0.05, active=False, resets=2)  # reset at the PLC: not yet confirmed
    assert view.status(t).active
    t = beat(view, t, t + CONFIRM_S, active=False, resets=2)
    assert not view.status(t).active


def test_a_forged_raise_stops_the_cell_until_the_plcs_heartbeat_confirms() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 0.5, active=False, resets=1)
    view.message(EStop(active=True, source="intruder", session="s1", resets=2**62), t)
    assert view.status(t).active
    t = beat(view, t, t + CONFIRM_S + 0.05, active=False, resets=1)
    assert not view.status(t).active


def test_a_forged_clear_between_the_plcs_heartbeats_clears_nothing() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 0.5, active=False, resets=1)
    t = beat(view, t, t + 0.2, active=True, resets=1)
    for _ in range(40):  # the forger copies the session and claims a reset, 20 times a beat
        for k in range(20):
            forged = EStop(active=False, source=PLC, seq=10_000 + k, session="s1", resets=2)
            view.message(forged, t + k * HEARTBEAT_PERIOD_S / 20)
        assert view.status(t + HEARTBEAT_PERIOD_S * 0.99).active
        t += HEARTBEAT_PERIOD_S
        view.message(EStop(active=True, source=PLC, session="s1", resets=1), t)
        assert view.status(t).active


def test_undecodable_data_and_a_flood_count_as_active_until_the_heartbeat_confirms() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 0.5, active=False, resets=1)
    view.undecodable(t, "not a cell protocol message")
    assert view.status(t).cause == "undecodable"
    t = beat(view, t, t + CONFIRM_S + 0.05, active=False, resets=1)
    assert not view.status(t).active
    view.overflow(t, 300)
    assert "300 message(s) went unread" in view.status(t).describe()
    t = beat(view, t, t + CONFIRM_S + 0.05, active=False, resets=1)
    assert not view.status(t).active


def test_a_restarted_plc_starts_latched_and_its_reset_clears() -> None:
    view = EStopView(0.0)
    t = beat(view, 0.0, 0.5, active=False, resets=3, session="old")
    t = beat(view, t, t + 0.2, active=True, resets=3, session="old")
    t += 1.0  # the PLC agent restarts: a new session, latched at start, reset by its operator
    t = beat(view, t, t + 0.2, active=True, resets=0, session="new")
    assert view.status(t).active
    t = beat(view, t, t + CONFIRM_S + 0.05, active=False, resets=1, session="new")
    assert not view.status(t).active


def test_inactive_messages_of_two_sessions_interleaved_never_confirm() -> None:
    view = EStopView(0.0)
    t = 0.0
    for _ in range(50):
        view.message(EStop(active=False, source=PLC, session="s1", resets=1), t)
        view.message(EStop(active=False, source=PLC, session="x", resets=9), t + 0.01)
        t += HEARTBEAT_PERIOD_S
    assert view.status(t).active


def test_the_lease_is_exclusive_and_says_who_holds_it() -> None:
    lease = CellLease()
    held = lease.acquire("controller/a", host="ws1", pid=42, run="r1", now=0.0, wall=0.0)
    with pytest.raises(LeaseHeld, match=r"held by controller/a \(pid 42 on ws1, run r1\) since "
                       r"1970-01-01 00:00:00 UTC"):  # fmt: skip
        lease.acquire("controller/b", host="ws2", pid=7, run="", now=1.0, wall=1.0)
    again = lease.acquire("controller/a", host="ws1", pid=42, run="r2", now=1.0, wall=1.0)
    assert again.id == held.id  # its holder asking again keeps its lease
    assert lease.authorise(held.id, 1.0, "move_l").holder == "controller/a"
    with pytest.raises(LeaseRefused, match="held by controller/a"):
        lease.authorise("forged", 1.0, "move_l")


def test_a_silent_lease_refuses_motion_then_lapses_and_a_gone_holder_ends_it() -> None:
    lease = CellLease(ttl_s=3.0, watchdog_s=0.15)
    held = lease.acquire("controller/a", host="", pid=1, run="", now=0.0, wall=0.0)
    assert lease.heartbeat(held.id, 0.1)
    assert not lease.heartbeat("forged", 0.2)
    assert lease.silence_s(0.3)[1] == pytest.approx(0.2)
    with pytest.raises(LeaseRefused, match=r"no heartbeat from controller/a for 0\.20 s"):
        lease.authorise(held.id, 0.3, "move_l")
    assert lease.current(3.2) is None  # lapsed: another may take the cell
    other = lease.acquire("controller/b", host="", pid=2, run="", now=3.2, wall=3.2)
    assert lease.holder_gone("controller/a") is None
    assert lease.holder_gone("controller/b") == other
    with pytest.raises(LeaseRefused, match="nobody holds the cell's lease"):
        lease.authorise(other.id, 3.3, "set_tool")
