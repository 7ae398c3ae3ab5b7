"""The receiving side of the cell's e-stop: the PLC's latched state, checked by its heartbeat.

The PLC owns the e-stop (ISO 13850): it latches it, publishes it with a heartbeat
(`HEARTBEAT_PERIOD_S`), and only its local operator resets it, which the message's
``resets`` counts. A receiver (every agent, the controller) keeps an `EStopView` and
treats the e-stop as active

- while no valid message has come for `HEARTBEAT_TIMEOUT_S` (the PLC is dead, frozen or
  cut off: missing heartbeat = active),
- from any message that says active, whoever sent it (raising is always safe),
- on data it cannot decode, and on a flood it cannot keep up with (what cannot be read
  might have been an e-stop),

and it clears only when one PLC session's heartbeat has said inactive, with nothing else
in between, for `CONFIRM_S` (three heartbeats). The PLC's own e-stop is latched: it says
inactive again only after a deliberate reset at the PLC, so a receiver never has to
believe a single message. A forged "inactive" cannot clear an active e-stop: the real
PLC's next heartbeat, 50 ms later, says active again and restarts the confirmation; a
forged "active" stops the cell until the real heartbeat has confirmed, for 150 ms, that
the PLC is not e-stopped. A PLC agent starts latched (a restart is not a reset), so an
inactive message with ``resets`` 0 (from a PLC older than protocol 1.4) never clears.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Literal

from cell.protocol import EStop

__all__ = [
    "CONFIRM_S",
    "HEARTBEAT_PERIOD_S",
    "HEARTBEAT_TIMEOUT_S",
    "EStopStatus",
    "EStopView",
]

HEARTBEAT_PERIOD_S = 0.05
"""The PLC publishes its e-stop this often (20 Hz), and on every change."""
HEARTBEAT_TIMEOUT_S = 0.5
"""No valid e-stop message for this long is an active e-stop (ten heartbeats). A PLC agent
that is killed is noticed at once by its liveliness token (`EStopView.lost`); this bound
is for one that freezes or is cut off, and leaves room for a loaded host's pauses (0.35 and
0.53 s were seen with the whole simulated cell on 2 busy cores)."""
CONFIRM_S = 0.15
"""A clear needs the PLC's inactive heartbeat this long, uninterrupted (three heartbeats)."""

Cause = Literal["clear", "raised", "heartbeat", "undecodable", "flood", "unconfirmed"]


@dataclass(frozen=True)
class EStopStatus:
    """What a receiver makes of the e-stop now."""

    active: bool
    cause: Cause
    source: str = ""
    reason: str = ""

    def describe(self) -> str:
        """In words, for a refusal or the operator's log."""
        if self.cause == "raised":
            return f"raised by {self.source}" + (f": {self.reason}" if self.reason else "")
        if self.cause == "clear":
            return "clear"
        return self.reason


_CLEAR = EStopStatus(False, "clear")


class EStopView:
    """One receiver's view of the PLC's e-stop; thread-safe, fed messages and the clock."""

    def __init__(
        self,
        now: float,
        *,
        timeout_s: float = HEARTBEAT_TIMEOUT_S,
        confirm_s: float = CONFIRM_S,
    ) -> None:
        self.timeout_s, self.confirm_s = timeout_s, confirm_s
        self._lock = threading.Lock()
        self._started = now
        self._latch: EStopStatus | None = None  # raised, undecodable or flood, until cleared
        self._last_valid: float | None = None  # arrival of the last valid message
        self._run: tuple[str, int, float] | None = None  # session, resets, start of inactive run
        self.last: EStop | None = None
        """The last valid message."""

    def message(self, estop: EStop, now: float) -> None:
        with self._lock:
            self.last = estop
            self._last_valid = now
            if estop.active:
                if self._latch is None or self._latch.cause != "raised":
                    self._latch = EStopStatus(True, "raised", estop.source, estop.reason)
                self._run = None
                return
            run = self._run
            if estop.resets < 1:
                self._run = None  # no PLC of protocol 1.4 says inactive before a reset
            elif run is None or run[:2] != (estop.session, estop.resets):
                self._run = (estop.session, estop.resets, now)

    def lost(self, now: float, why: str) -> None:
        """The PLC's liveliness token vanished: its heartbeat is gone, whatever came last."""
        with self._lock:
            if self._latch is None or self._latch.cause != "raised":
                self._latch = EStopStatus(True, "heartbeat", "", why[:500])
            self._run = None

    def undecodable(self, now: float, why: str) -> None:
        """Data on the e-stop key that does not decode: it might have been an e-stop."""
        with self._lock:
            if self._latch is None or self._latch.cause != "raised":
                reason = f"undecodable data on the e-stop key ({why})"
                self._latch = EStopStatus(True, "undecodable", "", reason[:500])
            self._run = None

    def overflow(self, now: float, dropped: int) -> None:
        """More e-stop messages than the receiver could read: some went unseen."""
        with self._lock:
            if self._latch is None or self._latch.cause != "raised":
                reason = f"the e-stop key is flooded: {dropped} message(s) went unread"
                self._latch = EStopStatus(True, "flood", "", reason)
            self._run = None

    def status(self, now: float) -> EStopStatus:
        with self._lock:
            confirmed = self._confirmed(now)
            if confirmed and self._latch is not None:
                self._latch = None
            if self._latch is not None:
                return self._latch
            if self._last_valid is None or now - self._last_valid > self.timeout_s:
                since = self._last_valid if self._last_valid is not None else self._started
                what = "yet" if self._last_valid is None else f"for {now - since:.2f} s"
                why = f"no e-stop heartbeat from the PLC {what}"
                return EStopStatus(True, "heartbeat", "", why)
            if not confirmed:
                return EStopStatus(
                    True,
                    "unconfirmed",
                    "",
                    "the PLC's heartbeat has not yet confirmed that the e-stop is reset",
                )
            return _CLEAR

    def _confirmed(self, now: float) -> bool:
        """An uninterrupted, fresh inactive heartbeat of one session for `confirm_s`."""
        run, last = self._run, self._last_valid
        if run is None or last is None or now - last > self.timeout_s:
            return False
        return now - run[2] >= self.confirm_s
