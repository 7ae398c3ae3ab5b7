"""What the dashboard reads from the bus: events in order and without loss, states latest-wins.

The dashboard is a subscriber like any other and commands nothing. Zenoh's
callbacks only copy the raw payload (never decode, never block), so a slow
viewer costs the publishers nothing:

- controller events, device events, the e-stop and liveliness changes go into
  one FIFO, in arrival order, every one of them;
- state streams (tracker, robot, PLC, modules, the robot's real-time loop) and simulation
  truth keep only
  the newest payload per key; the dashboard decodes and draws them at its frame
  rate, so a 1 kHz tracker costs one decode per frame, not a thousand.

The FIFO is bounded; if the dashboard ever falls that far behind, the excess is
counted and reported in the log rather than lost silently.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

from cell.bus import Bus
from cell.protocol import DeviceId

__all__ = ["Arrival", "Ingest"]

Channel = Literal["controller", "device_event", "estop", "alive"]

FIFO_CAPACITY = 100_000


@dataclass(frozen=True, slots=True)
class Arrival:
    """A raw sample as it arrived: channel, concrete key, payload, wall-clock arrival time."""

    channel: Channel
    key: str
    payload: bytes
    t_wall: float
    appeared: bool = True
    """For liveliness: the token appeared (PUT) or vanished (DELETE)."""


class Ingest:
    """The dashboard's subscriptions on one bus; close it before the bus.

    Declares the subscribers first and the dashboard's liveliness token last,
    so that whoever waits for the token (a controller starting a recorder)
    knows that every event published from then on is received.
    """

    def __init__(self, bus: Bus, name: str, *, sim_truth: bool = True) -> None:
        keys = bus.keys
        self.bus = bus
        self.token_key = keys.alive(DeviceId("dashboard", name))
        self._fifo: queue.SimpleQueue[Arrival] = queue.SimpleQueue()
        self._dropped = 0
        self._dropped_lock = threading.Lock()
        self._latest: dict[str, tuple[bytes, float]] = {}
        self._states_lock = threading.Lock()
        self._closers: list[Callable[[], Any]] = []
        session = bus.session
        fifos: tuple[tuple[str, Channel], ...] = (
            (keys.controller_event(), "controller"),
            (keys.events(), "device_event"),
            (keys.estop(), "estop"),
        )
        for key, channel in fifos:
            self._subscribe(session.declare_subscriber(key, self._fifo_callback(channel)))
        self._subscribe(session.declare_subscriber(keys.states(), self._on_state))
        self._subscribe(session.declare_subscriber(keys.realtimes(), self._on_state))
        if sim_truth:
            self._subscribe(session.declare_subscriber(keys.sim_bodies(), self._on_state))
        self._subscribe(
            session.liveliness().declare_subscriber(keys.alive_all(), self._on_alive, history=True)
        )
        self._token = session.liveliness().declare_token(self.token_key)
        self._closers.insert(0, self._token.undeclare)

    def _subscribe(self, subscriber: zenoh.Subscriber) -> None:
        self._closers.append(subscriber.undeclare)

    def _put(self, arrival: Arrival) -> None:
        if self._fifo.qsize() >= FIFO_CAPACITY:
            with self._dropped_lock:  # callbacks run on several zenoh threads
                self._dropped += 1
        else:
            self._fifo.put(arrival)

    def _fifo_callback(self, channel: Channel) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                key, payload = str(sample.key_expr), sample.payload.to_bytes()
                self._put(Arrival(channel, key, payload, time.time()))

        return on_sample

    def _on_state(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            entry = (sample.payload.to_bytes(), time.time())
            with self._states_lock:
                self._latest[str(sample.key_expr)] = entry

    def _on_alive(self, sample: zenoh.Sample) -> None:
        appeared = sample.kind == zenoh.SampleKind.PUT
        self._put(Arrival("alive", str(sample.key_expr), b"", time.time(), appeared))

    def events(self, timeout_s: float) -> list[Arrival]:
        """Every FIFO arrival so far, waiting up to ``timeout_s`` for the first one."""
        try:
            first = self._fifo.get(timeout=max(timeout_s, 0.0)) if timeout_s > 0 else None
        except queue.Empty:
            return []
        items = [first] if first is not None else []
        with contextlib.suppress(queue.Empty):
            while True:
                items.append(self._fifo.get_nowait())
        return items

    def states(self) -> dict[str, tuple[bytes, float]]:
        """The newest payload of every state key that arrived since the last call."""
        with self._states_lock:
            latest, self._latest = self._latest, {}
        return latest

    def take_dropped(self) -> int:
        """Events dropped because the FIFO was full, since the last call."""
        with self._dropped_lock:
            dropped, self._dropped = self._dropped, 0
        return dropped

    def close(self) -> None:
        closers, self._closers = self._closers, []
        for close in closers:
            with contextlib.suppress(zenoh.ZError):
                close()

    def __enter__(self) -> Ingest:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
