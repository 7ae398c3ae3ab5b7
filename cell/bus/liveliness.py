"""Liveliness: tokens an agent holds, and `AliveWatch` with appear/vanish callbacks."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import zenoh

from cell.bus.errors import DeadlineError, format_seconds
from cell.protocol import DeviceId, parse_key

if TYPE_CHECKING:
    from cell.bus.session import Bus

__all__ = ["AliveWatch", "Token"]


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
    within milliseconds; a frozen one when its own lease runs out.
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
        self._subscriber = bus.session.liveliness().declare_subscriber(
            self.key, self._on_sample, history=True
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            device = parse_key(str(sample.key_expr)).device
        except ValueError:
            return
        if device is None:
            return
        appeared = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if appeared:
                self._alive.add(device)
            else:
                self._alive.discard(device)
            self._cond.notify_all()
        callback = self._on_appear if appeared else self._on_vanish
        if callback is not None:
            self._bus._callback_lane().submit(lambda: callback(device))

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
