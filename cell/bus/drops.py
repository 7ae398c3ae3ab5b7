"""What a reader drops, counted by reason and logged at a bounded rate.

Whatever arrives over the network may be garbage. A reader (subscription, queryable,
liveliness watch) drops what it cannot use, counts it here and lives on. The first drop
of each reason is logged at once with its detail; later ones are summed and logged at
most once per `LOG_EVERY_S`, so a flood costs a line every few seconds, not one per sample.
"""

from __future__ import annotations

import logging
import threading
import time

__all__ = [
    "LOG_EVERY_S",
    "MAX_PAYLOAD_BYTES",
    "OVERFLOW",
    "OVERSIZED",
    "UNDECODABLE",
    "UNKNOWN_KEY",
    "Drops",
]

log = logging.getLogger("cell.bus.drops")

MAX_PAYLOAD_BYTES = 1 << 20
"""The largest payload any reader accepts (1 MiB); the routers cap messages at the same
size (deploy/*.json5). The largest legitimate message, a run's RunStarted event with its
task list, is a few kB."""
LOG_EVERY_S = 10.0

UNDECODABLE = "undecodable"  # not a cell message, another major version, or invalid
OVERSIZED = "oversized"  # above MAX_PAYLOAD_BYTES
OVERFLOW = "overflow"  # a bounded queue was full
UNKNOWN_KEY = "unknown_key"  # a key outside the cell's tree (liveliness)


class Drops:
    """Counts of what one reader dropped, by reason; thread-safe."""

    def __init__(self, reader: str, key: str) -> None:
        self.reader, self.key = reader, key
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self.last = ""
        """The detail of the latest drop, for an operator's message."""
        self._unlogged: dict[str, int] = {}
        self._logged_at: dict[str, float] = {}

    def add(self, reason: str, detail: str = "", count: int = 1) -> None:
        """Count ``count`` drops of ``reason``; log the first at once, then a sum now and then."""
        now = time.monotonic()
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + count
            self.last = f"{reason}: {detail}" if detail else reason
            last = self._logged_at.get(reason)
            if last is not None and now - last < LOG_EVERY_S:
                self._unlogged[reason] = self._unlogged.get(reason, 0) + count
                return
            earlier = self._unlogged.pop(reason, 0)
            self._logged_at[reason] = now
        more = f" ({earlier} more since the last report)" if earlier else ""
        log.warning(
            "%s dropped %d %s sample(s) on %s%s%s",
            self.reader,
            count,
            reason,
            self.key,
            more,
            f": {detail}" if detail else "",
        )

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())
