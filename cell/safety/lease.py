"""One owner for the robot: an exclusive lease on the cell, renewed by a cyclic heartbeat.

A controller takes the lease (the robot agent's ``lease`` command) before it moves
anything, and sends a heartbeat every `HEARTBEAT_PERIOD_S` while it holds it. The robot
agent keeps a `CellLease`:

- a second holder is refused at once, told who holds the cell and since when;
- a lease lapses when its heartbeat has been silent for `LEASE_TTL_S`, and ends at once
  when its holder's liveliness token vanishes;
- a motion, a tool or a soft servo is accepted only with the current lease, and only
  while its heartbeat is fresh;
- during a motion the heartbeat is a watchdog: silent for `WATCHDOG_S`, the robot stops,
  whatever other controllers hold tokens (KUKA RSI and ABB EGM stop the same way when
  their sensor falls silent).

Pure: the clock is passed in.
"""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass, replace
from datetime import UTC, datetime

__all__ = [
    "HEARTBEAT_PERIOD_S",
    "LEASE_TTL_S",
    "WATCHDOG_S",
    "CellLease",
    "Lease",
    "LeaseHeld",
    "LeaseRefused",
]

HEARTBEAT_PERIOD_S = 0.04
"""The lease holder's heartbeat period (25 Hz)."""
WATCHDOG_S = 0.2
"""A motion stops when the heartbeat has been silent this long: five heartbeats, the
issue's ceiling. The robot then stands still 55 ms later (the WebWare write, 5 ms, and a
50 ms ramp from 0.1 m/s). 160 ms tripped falsely during a full run on this loaded 2-core
host (a heartbeat thread starved for 161 ms)."""
LEASE_TTL_S = 3.0
"""A lease whose heartbeat has been silent this long lapses; another controller may then
take the cell."""


@dataclass(frozen=True)
class Lease:
    id: str
    holder: str
    host: str
    pid: int
    run: str
    since: float  # UTC seconds since the epoch
    heartbeat_at: float  # the clock's time of the last heartbeat (or the grant)

    def describe(self) -> str:
        """Who holds it and since when, for a refusal."""
        who = f"pid {self.pid} on {self.host}" if self.host else f"pid {self.pid}"
        run = f", run {self.run}" if self.run else ""
        since = datetime.fromtimestamp(self.since, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        return f"{self.holder} ({who}{run}) since {since}"


class LeaseHeld(Exception):  # noqa: N818 - a refusal, named after what the robot answers
    """The cell's lease is held by another controller."""

    def __init__(self, lease: Lease, silent_s: float) -> None:
        self.lease = lease
        super().__init__(
            f"the cell is held by {lease.describe()}, its heartbeat {silent_s:.1f} s ago: "
            "wait for its run to end, or stop it"
        )


class LeaseRefused(Exception):  # noqa: N818
    """A command that needs the lease came without the current one, or with a silent one."""


class CellLease:
    """The lease table of one robot agent; thread-safe."""

    def __init__(self, *, ttl_s: float = LEASE_TTL_S, watchdog_s: float = WATCHDOG_S) -> None:
        self.ttl_s, self.watchdog_s = ttl_s, watchdog_s
        self._lock = threading.Lock()
        self._lease: Lease | None = None

    def current(self, now: float) -> Lease | None:
        with self._lock:
            return self._current(now)

    def _current(self, now: float) -> Lease | None:
        lease = self._lease
        if lease is not None and now - lease.heartbeat_at > self.ttl_s:
            self._lease = lease = None
        return lease

    def acquire(
        self, holder: str, *, host: str, pid: int, run: str, now: float, wall: float
    ) -> Lease:
        """Grant the lease, or raise `LeaseHeld`. Its holder asking again keeps its lease."""
        with self._lock:
            lease = self._current(now)
            if lease is not None and lease.holder != holder:
                raise LeaseHeld(lease, now - lease.heartbeat_at)
            if lease is not None:
                self._lease = lease = replace(lease, run=run or lease.run, heartbeat_at=now)
                return lease
            self._lease = lease = Lease(
                secrets.token_hex(8), holder, host, pid, run, wall, heartbeat_at=now
            )
            return lease

    def heartbeat(self, lease_id: str, now: float) -> bool:
        """Renew the lease ``lease_id``; False if it is not the current one."""
        with self._lock:
            lease = self._current(now)
            if lease is None or lease.id != lease_id:
                return False
            if now > lease.heartbeat_at:
                self._lease = replace(lease, heartbeat_at=now)
            return True

    def release(self, lease_id: str) -> bool:
        with self._lock:
            if self._lease is None or self._lease.id != lease_id:
                return False
            self._lease = None
            return True

    def holder_gone(self, holder: str) -> Lease | None:
        """The holder's liveliness token vanished: its lease ends now (returned, or None)."""
        with self._lock:
            lease = self._lease
            if lease is None or lease.holder != holder:
                return None
            self._lease = None
            return lease

    def authorise(self, lease_id: str, now: float, what: str) -> Lease:
        """The current lease if ``lease_id`` is it and its heartbeat is fresh; else raise
        `LeaseRefused` saying why."""
        with self._lock:
            lease = self._current(now)
        if lease is None:
            raise LeaseRefused(
                f"{what} refused: nobody holds the cell's lease; a controller takes it "
                "(command lease) before it moves anything"
            )
        if lease_id != lease.id:
            raise LeaseRefused(f"{what} refused: the cell is held by {lease.describe()}")
        silent = now - lease.heartbeat_at
        if silent > self.watchdog_s:
            raise LeaseRefused(
                f"{what} refused: no heartbeat from {lease.holder} for {silent:.2f} s "
                f"(watchdog {self.watchdog_s:g} s)"
            )
        return lease

    def silence_s(self, now: float) -> tuple[Lease | None, float]:
        """The current lease (or None) and how long its heartbeat has been silent."""
        with self._lock:
            lease = self._current(now)
        return lease, (0.0 if lease is None else now - lease.heartbeat_at)
