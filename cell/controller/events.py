"""Controller events: one stream for the bus (the dashboard), the terminal and any observer.

Every event is a `cell.protocol` controller event model, emitted as it happens and after
the journal has committed what it reports, so an observer never sees what the journal
could lose. Observers must not block: the bus publisher only hands the message to zenoh,
the terminal only redraws.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Protocol

from cell.protocol import Message

if TYPE_CHECKING:
    from cell.bus import Bus

log = logging.getLogger(__name__)


class EventSink(Protocol):
    def publish(self, event: Message) -> None: ...


class BusEvents:
    """Publishes on ``cell/<cell>/controller/event`` with the EVENT quality (BLOCK)."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._key = bus.keys.controller_event()

    def publish(self, event: Message) -> None:
        self._bus.put(self._key, event)


class Events:
    """Fans each event out to every sink; a failing sink is logged, never fatal to the run."""

    def __init__(self, *sinks: EventSink) -> None:
        self._sinks = list(sinks)
        self._lock = threading.RLock()  # a sink may cause an event (a fault) itself

    def add(self, sink: EventSink) -> None:
        self._sinks.append(sink)

    @staticmethod
    def now() -> float:
        """The events' clock: wall time in seconds since the epoch, like the journal's."""
        return time.time()

    def publish(self, event: Message) -> None:
        with self._lock:  # events from the watchdog's thread keep their order
            for sink in self._sinks:
                try:
                    sink.publish(event)
                except Exception:
                    log.exception("controller event sink %r failed", sink)
