"""Subscribing: `Latest` (the newest sample) and `Queue` (every sample, bounded).

The zenoh callback only copies the raw payload and hands it over; decoding happens in
the reader's thread, so subscriptions never block zenoh's dispatch threads.
"""

from __future__ import annotations

import contextlib
import itertools
import queue as queue_module
import threading
import time
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from cell.bus.errors import BusClosedError, DeadlineError, QueueOverflowError, format_seconds
from cell.protocol import decode

if TYPE_CHECKING:
    from cell.bus.session import Bus

__all__ = ["Latest", "Queue"]

M = TypeVar("M", bound=BaseModel)

_Raw = tuple[str, bytes, float]  # concrete key, payload, time.monotonic() on arrival


class _Subscription:
    """Common part of `Latest` and `Queue`: a callback subscriber that keeps raw payloads.

    Hand-offs to readers go through `queue.SimpleQueue` (C, no Python-level
    waiter list), measured faster than `threading.Condition` at p50 and p99
    (`cell bench bus --section encoding`).
    """

    def __init__(self, bus: Bus, key: str, model: type[Any]) -> None:
        self.key = key
        self._model = model
        self._reader = bus.name
        self._closed = False
        self._subscriber = bus.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._store((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    def _store(self, raw: _Raw) -> None:
        raise NotImplementedError

    def _wake_readers(self) -> None:
        raise NotImplementedError

    def _decode(self, key: str, payload: bytes) -> Any:
        return decode(payload, self._model, key=key, reader=self._reader)

    def _closed_error(self) -> BusClosedError:
        return BusClosedError(f"subscription on {self.key} is closed")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()
        self._wake_readers()


class Latest(_Subscription, Generic[M]):
    """The newest sample of a key (a ring of one): a slow reader never lags behind.

    Decoding is lazy and cached, so samples nobody reads cost only a copy.
    """

    def __init__(self, bus: Bus, key: str, model: type[M]) -> None:
        self._slot: tuple[int, _Raw] | None = None  # (arrival number, raw), replaced whole
        self._arrivals = itertools.count(1)
        self._cached: tuple[int, M] | None = None
        self._signal: queue_module.SimpleQueue[None] = queue_module.SimpleQueue()
        self._waiters = 0
        self._waiters_lock = threading.Lock()
        super().__init__(bus, key, model)

    def _store(self, raw: _Raw) -> None:
        self._slot = (next(self._arrivals), raw)
        for _ in range(self._waiters):
            self._signal.put(None)

    def _wake_readers(self) -> None:
        for _ in range(self._waiters + 1):
            self._signal.put(None)

    def _current(self) -> tuple[int, M] | None:
        slot, cached = self._slot, self._cached
        if slot is None:
            return None
        if cached is not None and cached[0] == slot[0]:
            return cached
        arrival, (key, payload, _) = slot
        value = (arrival, self._decode(key, payload))
        if self._cached is None or self._cached[0] < arrival:
            self._cached = value
        return value

    def latest(self) -> M | None:
        """The newest sample, or None before the first one arrived."""
        current = self._current()
        return None if current is None else current[1]

    def age_s(self) -> float | None:
        """Seconds since the newest sample arrived here (local clock), or None."""
        slot = self._slot
        return None if slot is None else time.monotonic() - slot[1][2]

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
                current = self._current()
                assert current is not None
                seen, message = current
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
                if slot[1][2] > t_monotonic:
                    current = self._current()
                    assert current is not None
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

    Lossless while the reader keeps within ``capacity`` samples of the
    publisher (the default, 10 000, is 40 s of a 250 Hz stream). When full,
    arriving samples are dropped and counted, and the next read raises
    `QueueOverflowError` once: loss is never silent. Samples queued before
    `close` can still be read; after them reads raise `BusClosedError`.
    """

    def __init__(self, bus: Bus, key: str, model: type[M], capacity: int = 10_000) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self._items: queue_module.SimpleQueue[_Raw | None] = queue_module.SimpleQueue()
        self._dropped = 0
        self._dropped_lock = threading.Lock()
        super().__init__(bus, key, model)

    def _store(self, raw: _Raw) -> None:
        if self._items.qsize() >= self.capacity:
            with self._dropped_lock:
                self._dropped += 1
        else:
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
            raise QueueOverflowError(self.key, dropped, self.capacity)

    def _take(self, raw: _Raw | None) -> tuple[str, M]:
        if raw is None:
            self._items.put(None)
            raise self._closed_error()
        key, payload, _ = raw
        return key, self._decode(key, payload)

    def get_with_key(self, timeout_s: float) -> tuple[str, M]:
        """The oldest sample and the concrete key it came on; waits up to ``timeout_s``."""
        self._check_overflow()
        try:
            raw = self._items.get(timeout=max(timeout_s, 0.0))
        except queue_module.Empty:
            raise DeadlineError(
                f"no sample on {self.key} within {format_seconds(timeout_s)} s"
            ) from None
        return self._take(raw)

    def get(self, timeout_s: float) -> M:
        """The oldest sample; waits up to ``timeout_s``."""
        return self.get_with_key(timeout_s)[1]

    def get_nowait(self) -> M | None:
        self._check_overflow()
        try:
            raw = self._items.get_nowait()
        except queue_module.Empty:
            return None
        return self._take(raw)[1]

    def drain(self) -> list[M]:
        """Everything queued now, oldest first."""
        self._check_overflow()
        items = []
        with contextlib.suppress(queue_module.Empty, BusClosedError):
            while True:
                items.append(self._take(self._items.get_nowait())[1])
        return items

    def __len__(self) -> int:
        return self._items.qsize()
