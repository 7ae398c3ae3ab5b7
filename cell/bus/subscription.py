"""Subscribing: `Latest` (the newest sample) and `Queue` (every sample, bounded).

The zenoh callback only checks the payload's size, copies it and hands it over; decoding
happens in the reader's thread, so subscriptions never block zenoh's dispatch threads.
A reader never dies of what arrives: a payload above `MAX_PAYLOAD_BYTES` or one that does
not decode into the reader's model is dropped and counted (`Drops`), and the reader goes
on with the next one. `Latest` answers with the newest sample that decoded; its age is
that sample's, so a stream of garbage looks stale, as it should.
"""

from __future__ import annotations

import contextlib
import itertools
import queue as queue_module
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from cell.bus.drops import MAX_PAYLOAD_BYTES, OVERFLOW, OVERSIZED, UNDECODABLE, Drops
from cell.bus.errors import BusClosedError, DeadlineError, QueueOverflowError, format_seconds
from cell.protocol import DecodeError, decode

if TYPE_CHECKING:
    from cell.bus.session import Bus

__all__ = ["Latest", "Queue"]

M = TypeVar("M", bound=BaseModel)

_Raw = tuple[str, bytes, float]  # concrete key, payload, time.monotonic() on arrival

OnDrop = Callable[[str, str], None]
"""Told of every drop: ``(reason, detail)``; called on the reader's or zenoh's thread."""


class _Subscription:
    """Common part of `Latest` and `Queue`: a callback subscriber that keeps raw payloads.

    Hand-offs to readers go through `queue.SimpleQueue` (C, no Python-level
    waiter list), measured faster than `threading.Condition` at p50 and p99
    (`cell bench bus --section encoding`).
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        model: type[Any],
        on_drop: OnDrop | None = None,
        max_payload_bytes: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        self.key = key
        self._model = model
        self._reader = bus.name
        self._closed = False
        self._on_drop = on_drop
        self._max_payload = max_payload_bytes
        self.drops = Drops(bus.name, key)
        self._bus_readers = bus._readers
        self._bus_readers.append(self.drops)
        self._subscriber = bus.session.declare_subscriber(key, self._on_sample)

    def _drop(self, reason: str, detail: str = "", count: int = 1) -> None:
        self.drops.add(reason, detail, count)
        if self._on_drop is not None:
            self._on_drop(reason, detail)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        size = len(sample.payload)
        if size > self._max_payload:
            self._drop(OVERSIZED, f"{size} bytes, limit {self._max_payload}")
            return
        self._store((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    def _store(self, raw: _Raw) -> None:
        raise NotImplementedError

    def _wake_readers(self) -> None:
        raise NotImplementedError

    def _decode(self, key: str, payload: bytes) -> Any:
        """The message, or None (dropped and counted) when the payload is not one."""
        try:
            return decode(payload, self._model, key=key, reader=self._reader)
        except DecodeError as exc:
            self._drop(UNDECODABLE, str(exc))
            return None

    def _closed_error(self) -> BusClosedError:
        return BusClosedError(f"subscription on {self.key} is closed")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()
        with contextlib.suppress(ValueError):
            self._bus_readers.remove(self.drops)
        self._wake_readers()


class Latest(_Subscription, Generic[M]):
    """The newest sample of a key that decodes (a ring of one): a slow reader never lags behind.

    Decoding is lazy and cached, so samples nobody reads cost only a copy. A sample that
    does not decode is dropped and counted; `latest` still gives the newest one that did,
    and `age_s` is that one's age.
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        model: type[M],
        on_drop: OnDrop | None = None,
        max_payload_bytes: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        self._slot: tuple[int, _Raw] | None = None  # (arrival number, raw), replaced whole
        self._arrivals = itertools.count(1)
        self._good: tuple[int, M, float] | None = None  # arrival number, message, arrival time
        self._tried = 0  # the newest arrival number decoded, well or not
        self._decode_lock = threading.Lock()
        self._signal: queue_module.SimpleQueue[None] = queue_module.SimpleQueue()
        self._waiters = 0
        self._waiters_lock = threading.Lock()
        super().__init__(bus, key, model, on_drop, max_payload_bytes)

    def _store(self, raw: _Raw) -> None:
        self._slot = (next(self._arrivals), raw)
        for _ in range(self._waiters):
            self._signal.put(None)

    def _wake_readers(self) -> None:
        for _ in range(self._waiters + 1):
            self._signal.put(None)

    def _current(self) -> tuple[int, M, float] | None:
        """The newest sample that decoded: (arrival number, message, arrival time)."""
        slot = self._slot
        if slot is not None and slot[0] > self._tried:
            with self._decode_lock:
                slot = self._slot
                if slot is not None and slot[0] > self._tried:
                    arrival, (key, payload, arrived) = slot
                    message = self._decode(key, payload)
                    self._tried = arrival
                    good = self._good
                    if message is not None and (good is None or good[0] < arrival):
                        self._good = (arrival, message, arrived)
        return self._good

    def latest(self) -> M | None:
        """The newest sample that decoded, or None before the first one arrived."""
        current = self._current()
        return None if current is None else current[1]

    def age_s(self) -> float | None:
        """Seconds since the newest sample that decoded arrived here (local clock), or None."""
        current = self._current()
        return None if current is None else time.monotonic() - current[2]

    def wait_newer(self, after_seq: int | None, timeout_s: float) -> M:
        """The newest sample whose ``seq`` differs from ``after_seq``; waits up to ``timeout_s``.

        ``after_seq`` None takes any sample, so it returns at once when one has
        arrived. "Differs" rather than "greater" so that a publisher that
        restarted at seq 0 is not ignored.
        """
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            slot = self._slot
            if slot is not None and slot[0] != seen:
                seen = slot[0]
                current = self._current()
                if current is not None:
                    message = current[1]
                    if after_seq is None or getattr(message, "seq", None) != after_seq:
                        return message
                continue
            self._wait_arrival(seen, deadline, after_seq, timeout_s)

    def wait_after(self, t_monotonic: float, timeout_s: float) -> M:
        """The newest sample that arrived after ``t_monotonic`` (this process's clock).

        Waits up to ``timeout_s``; a sample already here that arrived later returns at once.
        """
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            slot = self._slot
            if slot is not None and slot[0] != seen:
                seen = slot[0]
                current = self._current()
                if current is not None and current[2] > t_monotonic:
                    return current[1]
                continue
            self._wait_arrival(seen, deadline, None, timeout_s, after=t_monotonic)

    def _wait_arrival(
        self,
        seen: int,
        deadline: float,
        after_seq: int | None,
        timeout_s: float,
        after: float | None = None,
    ) -> None:
        with self._waiters_lock:
            self._waiters += 1
        try:
            slot = self._slot  # checked again after registering, so no arrival is missed
            if slot is not None and slot[0] != seen:
                return
            if self._closed:
                raise self._closed_error()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                newer = "" if after_seq is None else f" newer than seq {after_seq}"
                if after is not None:
                    newer = " arriving after the wait began"
                raise DeadlineError(
                    f"no sample{newer} on {self.key} within {format_seconds(timeout_s)} s"
                )
            with contextlib.suppress(queue_module.Empty):
                self._signal.get(timeout=remaining)
        finally:
            with self._waiters_lock:
                self._waiters -= 1


class Queue(_Subscription, Generic[M]):
    """Every sample of a key expression in arrival order, bounded at ``capacity``.

    Lossless while the reader keeps within ``capacity`` samples and ``max_bytes`` of the
    publisher (the default, 10 000, is 40 s of a 250 Hz stream). When full, arriving
    samples are dropped and counted, and the next read raises `QueueOverflowError` once:
    loss is never silent. Samples that do not decode are dropped, counted and skipped.
    Samples queued before `close` can still be read; after them reads raise
    `BusClosedError`.
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        model: type[M],
        capacity: int = 10_000,
        on_drop: OnDrop | None = None,
        max_bytes: int = 64 << 20,
        max_payload_bytes: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._items: queue_module.SimpleQueue[_Raw | None] = queue_module.SimpleQueue()
        self._dropped = 0
        self._bytes = 0
        self._dropped_lock = threading.Lock()
        super().__init__(bus, key, model, on_drop, max_payload_bytes)

    def _store(self, raw: _Raw) -> None:
        size = len(raw[1])
        with self._dropped_lock:
            full = self._items.qsize() >= self.capacity or self._bytes + size > self.max_bytes
            if full:
                self._dropped += 1
            else:
                self._bytes += size
                self._items.put(raw)

    def _wake_readers(self) -> None:
        self._items.put(None)  # end marker; each reader that meets it puts it back

    @property
    def dropped(self) -> int:
        """Samples dropped since the last `QueueOverflowError` was raised."""
        return self._dropped

    def _check_overflow(self) -> None:
        if self._dropped:
            with self._dropped_lock:
                dropped, self._dropped = self._dropped, 0
            self.drops.add(OVERFLOW, f"the reader fell {self.capacity} behind", dropped)
            raise QueueOverflowError(self.key, dropped, self.capacity)

    def _take(self, raw: _Raw | None) -> tuple[str, M] | None:
        """The decoded sample, or None for one that did not decode (dropped and counted)."""
        if raw is None:
            self._items.put(None)
            raise self._closed_error()
        key, payload, _ = raw
        with self._dropped_lock:
            self._bytes -= len(payload)
        message = self._decode(key, payload)
        return None if message is None else (key, message)

    def get_with_key(self, timeout_s: float) -> tuple[str, M]:
        """The oldest sample and the concrete key it came on; waits up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._check_overflow()
            try:
                raw = self._items.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue_module.Empty:
                raise DeadlineError(
                    f"no sample on {self.key} within {format_seconds(timeout_s)} s"
                ) from None
            taken = self._take(raw)
            if taken is not None:
                return taken

    def get(self, timeout_s: float) -> M:
        """The oldest sample; waits up to ``timeout_s``."""
        return self.get_with_key(timeout_s)[1]

    def get_nowait(self) -> M | None:
        self._check_overflow()
        while True:
            try:
                raw = self._items.get_nowait()
            except queue_module.Empty:
                return None
            taken = self._take(raw)
            if taken is not None:
                return taken[1]

    def drain(self) -> list[M]:
        """Everything queued now that decodes, oldest first."""
        self._check_overflow()
        items = []
        with contextlib.suppress(queue_module.Empty, BusClosedError):
            while True:
                taken = self._take(self._items.get_nowait())
                if taken is not None:
                    items.append(taken[1])
        return items

    def __len__(self) -> int:
        return self._items.qsize()
