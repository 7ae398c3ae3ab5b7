"""`Bus`: a zenoh session with the cell's keys, typed messages and clean closing."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import zenoh
from pydantic import BaseModel

from cell.bus.client import Client
from cell.bus.drops import Drops
from cell.bus.errors import BusClosedError
from cell.bus.liveliness import AliveWatch, Token
from cell.bus.publisher import Publisher
from cell.bus.qos import EVENT, STREAM, Qos
from cell.bus.service import CommandHandler, Lane, Served
from cell.bus.subscription import Latest, OnDrop, Queue
from cell.protocol import DeviceId, Keys, command, encode

__all__ = ["Bus"]

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)
Req = TypeVar("Req", bound=BaseModel)


class _Closable(Protocol):
    def close(self) -> None: ...


T = TypeVar("T", bound=_Closable)


class Bus(Client):
    """A zenoh session with the cell's keys, typed messages and clean closing.

    Everything declared through it is undeclared by `close` (or leaving the
    ``with`` block), before the session closes.
    """

    def __init__(self, session: zenoh.Session, *, cell_id: str, name: str) -> None:
        self.session = session
        self.keys = Keys(cell_id)
        self.name = name
        self.transport = ""  # how the session talks, e.g. "mutual TLS as robot-r1" (open_session)
        self.config: zenoh.Config | None = None  # what it was opened with (open_session)
        self._owned: list[Any] = []
        self._lock = threading.Lock()
        self._callbacks: Lane | None = None
        self._watch: AliveWatch | None = None
        self._closed = False
        self._readers: list[Drops] = []

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _own(self, make: Callable[[], T]) -> T:
        """Declare through ``make`` and keep the result to close it with the bus."""
        if self._closed:
            raise BusClosedError(f"{self.name}: the bus is closed")
        item = make()
        with self._lock:
            closed = self._closed
            if not closed:
                self._owned.append(item)
        if closed:
            item.close()
            raise BusClosedError(f"{self.name}: the bus is closed")
        return item

    def _callback_lane(self) -> Lane:
        with self._lock:
            if self._callbacks is None:
                self._callbacks = Lane(f"{self.name} callbacks")
            return self._callbacks

    # publish
    def publisher(self, key: str, qos: Qos = STREAM) -> Publisher:
        """A declared publisher; the default QoS is that of state streams."""
        return self._own(lambda: Publisher(self, key, qos))

    def put(self, key: str, message: BaseModel, qos: Qos = EVENT) -> None:
        """Publish one message; the default QoS is that of events (BLOCK)."""
        self.session.put(
            key,
            encode(message),
            congestion_control=qos.congestion_control,
            priority=qos.priority,
            express=qos.express,
        )

    # subscribe
    def latest(self, key: str, model: type[M], on_drop: OnDrop | None = None) -> Latest[M]:
        return self._own(lambda: Latest(self, key, model, on_drop))

    def queue(
        self,
        key: str,
        model: type[M],
        capacity: int = 10_000,
        on_drop: OnDrop | None = None,
    ) -> Queue[M]:
        return self._own(lambda: Queue(self, key, model, capacity, on_drop))

    def dropped(self) -> dict[str, dict[str, int]]:
        """What this bus's readers dropped so far: key → reason → count (docs/bus.md)."""
        totals: dict[str, dict[str, int]] = {}
        for drops in list(self._readers):
            for reason, count in drops.counts().items():
                per_key = totals.setdefault(drops.key, {})
                per_key[reason] = per_key.get(reason, 0) + count
        return totals

    # query
    # serve
    def serve(
        self,
        key: str,
        request_model: type[Req],
        handler: CommandHandler[Req],
        reply_model: type[BaseModel] | None = None,
    ) -> Served[Req]:
        """Answer queries on ``key`` with ``handler(request, context) -> reply``.

        With ``reply_model``, a reply of another type is refused as ``internal``.
        """
        return self._own(lambda: Served(self, key, request_model, handler, reply_model))

    def serve_command(
        self, device: DeviceId, verb: str, handler: CommandHandler[Any]
    ) -> Served[Any]:
        """`serve` a command of `cell.protocol.COMMANDS` for ``device``."""
        spec = command(device.kind, verb)
        return self.serve(self.keys.cmd(device, verb), spec.request, handler, spec.reply)

    # liveliness
    def declare_alive(self, device: DeviceId) -> None:
        """Hold the liveliness token of ``device`` until the bus closes."""
        self.declare_token(self.keys.alive(device))

    def declare_token(self, key: str) -> None:
        """Hold a liveliness token on any key (e.g. a simulated agent's) until the bus closes."""
        self._own(lambda: Token(self.session.liveliness().declare_token(key)))

    def watch_alive(
        self,
        on_appear: Callable[[DeviceId], None] | None = None,
        on_vanish: Callable[[DeviceId], None] | None = None,
        key: str | None = None,
    ) -> AliveWatch:
        """Watch liveliness tokens (all of the cell by default)."""
        return self._own(lambda: AliveWatch(self, on_appear, on_vanish, key))

    def presence(self) -> AliveWatch:
        """This bus's own watch of every liveliness token of the cell, made on first use.

        Once it exists, a query that gets no reply also says whether the
        device holds a token.
        """
        if self._watch is None:
            self._watch = self.watch_alive()
        return self._watch

    def wait_for(self, device: DeviceId, timeout_s: float) -> None:
        """Return once ``device`` is alive on the bus; raise `DeadlineError` otherwise."""
        self.presence().wait_for(device, timeout_s)

    def close(self) -> None:
        """Undeclare everything declared through this bus, then close the session."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            owned, self._owned = self._owned, []
            callbacks, self._callbacks = self._callbacks, None
        for item in reversed(owned):
            try:
                item.close()
            except Exception:
                log.exception("%s: closing %r failed", self.name, item)
        if callbacks is not None:
            callbacks.close()
        with contextlib.suppress(zenoh.ZError):
            self.session.close()
