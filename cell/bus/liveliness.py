"""Liveliness: tokens an agent holds, and `AliveWatch` with appear/vanish callbacks."""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import zenoh

from cell.bus.drops import OVERFLOW, UNKNOWN_KEY, Drops
from cell.bus.errors import DeadlineError, format_seconds
from cell.protocol import DeviceId, parse_key

if TYPE_CHECKING:
    from cell.bus.session import Bus

log = logging.getLogger(__name__)

__all__ = ["MAX_TRACKED", "AliveWatch", "Token"]

MAX_TRACKED = 1024
"""Tokens one watch keeps track of; a cell has a few dozen. Beyond, new ones are dropped
and counted, so a flood of made-up tokens cannot grow a watcher without bound."""


class Token:
    def __init__(self, token: zenoh.LivelinessToken) -> None:
        self._token = token

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._token.undeclare()


class AliveWatch:
    """Which devices hold a liveliness token, with appear/vanish callbacks.

    Callbacks run on the bus's callback thread, in order, so they may block
    briefly (send a stop) without holding up zenoh. A killed process vanishes
    within milliseconds; a frozen one when its own lease runs out. Changes that arrive
    faster than the callbacks run are coalesced per device, keeping the last two (so a
    vanish followed by a return is still told as both): a flood of tokens appearing and
    vanishing costs bounded memory, and the callbacks see each device's latest state.
    """

    def __init__(
        self,
        bus: Bus,
        on_appear: Callable[[DeviceId], None] | None = None,
        on_vanish: Callable[[DeviceId], None] | None = None,
        key: str | None = None,
    ) -> None:
        self.key = key or bus.keys.alive_all()
        self._bus = bus
        self._on_appear, self._on_vanish = on_appear, on_vanish
        self._alive: set[DeviceId] = set()
        self._cond = threading.Condition()
        self._pending: dict[DeviceId, list[bool]] = {}  # device -> its last changes, in order
        self._delivering = False
        self.drops = Drops(bus.name, self.key)
        bus._readers.append(self.drops)
        self._subscriber = bus.session.liveliness().declare_subscriber(
            self.key, self._on_sample, history=True
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _on_change(self, key: str, appeared: bool) -> None:
        """The token on ``key`` appeared (or vanished), from zenoh or from `resync`."""
        try:
            device = parse_key(key).device
        except ValueError:
            device = None
        if device is None:
            self.drops.add(UNKNOWN_KEY, key[:200])
            return
        with self._cond:
            known = device in self._alive or device in self._pending
            if not known and len(self._alive) + len(self._pending) >= MAX_TRACKED:
                self.drops.add(OVERFLOW, f"more than {MAX_TRACKED} tokens; {key[:200]} ignored")
                return
            if appeared:
                self._alive.add(device)
            else:
                self._alive.discard(device)
            self._cond.notify_all()
            if self._on_appear is None and self._on_vanish is None:
                return
            changes = self._pending.setdefault(device, [])
            if not changes or changes[-1] != appeared:
                changes.append(appeared)
                del changes[:-2]
            deliver, self._delivering = not self._delivering, True
        if deliver:
            self._bus._callback_lane().submit(self._deliver)

    def _deliver(self) -> None:
        """On the callback lane: tell the callbacks every pending change, device by device."""
        while True:
            with self._cond:
                if not self._pending:
                    self._delivering = False
                    return
                device = next(iter(self._pending))
                changes = self._pending.pop(device)
            for appeared in changes:
                callback = self._on_appear if appeared else self._on_vanish
                if callback is not None:
                    try:
                        callback(device)
                    except Exception:
                        log.exception("%s: a liveliness callback failed on %s", self.key, device)

    def resync(self, timeout_s: float = 0.5) -> frozenset[DeviceId]:
        """Ask the router which tokens exist and take in those this watch missed.

        A session that lost its router and came back may not be told again of tokens that
        did not change meanwhile; a watcher that misses a device calls this (off zenoh's
        threads: it waits for the answer). Only appearances are taken from the answer,
        since an answer cut short by ``timeout_s`` proves nothing gone. Returns those found.
        """
        found = set()
        for reply in self._bus.session.liveliness().get(self.key, timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                device = parse_key(str(reply.ok.key_expr)).device
            except ValueError:
                continue
            if device is not None:
                found.add(device)
        for device in found:
            with self._cond:
                missed = device not in self._alive
            if missed:
                log.warning("%s: %s holds a token this watch had missed", self.key, device)
                self._on_change(self._bus.keys.alive(device), True)
        return frozenset(found)

    def alive(self) -> frozenset[DeviceId]:
        with self._cond:
            return frozenset(self._alive)

    def is_alive(self, device: DeviceId) -> bool:
        with self._cond:
            return device in self._alive

    def wait_for(self, device: DeviceId, timeout_s: float) -> None:
        """Return once ``device`` holds a token; raise `DeadlineError` after ``timeout_s``."""
        self._wait(device, True, timeout_s)

    def wait_gone(self, device: DeviceId, timeout_s: float) -> None:
        """Return once ``device`` holds no token; raise `DeadlineError` after ``timeout_s``."""
        self._wait(device, False, timeout_s)

    def _wait(self, device: DeviceId, present: bool, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (device in self._alive) != present:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    state = "appear on" if present else "leave"
                    raise DeadlineError(
                        f"{device} did not {state} the bus within {format_seconds(timeout_s)} s "
                        f"(liveliness token {self._bus.keys.alive(device)})"
                    )
                self._cond.wait(remaining)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()
        with contextlib.suppress(ValueError):
            self._bus._readers.remove(self.drops)
