"""The errors `cell.bus` raises, and how its messages print seconds."""

from __future__ import annotations

from cell.protocol import ErrorReply

__all__ = [
    "BusClosedError",
    "BusConfigError",
    "BusError",
    "CommandError",
    "DeadlineError",
    "QueryCancelledError",
    "QueueOverflowError",
    "ReplyConflictError",
]


class BusError(RuntimeError):
    """Base of the errors this module raises."""


class BusConfigError(BusError):
    """A zenoh config that cannot be loaded or a session that cannot be opened."""


class BusClosedError(BusError):
    """Use of a subscription or bus after it was closed."""


class DeadlineError(BusError, TimeoutError):
    """Nothing came within the deadline: no reply, no sample, no liveliness token."""


class QueryCancelledError(BusError):
    """A query given up before its deadline because its ``cancel`` token was cancelled."""


class ReplyConflictError(BusError):
    """More than one reply to a query that one session alone may answer.

    ``repliers`` are the zenoh session ids that answered, in order of arrival.
    """

    def __init__(self, key: str, repliers: list[str]) -> None:
        super().__init__(
            f"{len(repliers)} replies to {key}, from sessions {', '.join(repliers)}: only "
            "one session may answer it; another process answers in its name"
        )
        self.key, self.repliers = key, repliers


class QueueOverflowError(BusError):
    """A `Queue` was full and had to drop samples; raised once by the next read."""

    def __init__(self, key: str, dropped: int, capacity: int) -> None:
        super().__init__(
            f"queue on {key} overflowed: {dropped} sample(s) dropped because the reader fell "
            f"{capacity} behind; read faster or give the queue a larger capacity"
        )
        self.key, self.dropped, self.capacity = key, dropped, capacity


class CommandError(BusError):
    """A command refused or failed: raised by a handler, re-raised to the querier.

    An agent's handler raises ``CommandError(code, reason)``; the querier
    receives it with ``device`` filled in, e.g. ``robot/r1 refused cmd/move_l:
    unreachable: target is 2.9 m from the base, the reach is 2.55 m``.
    """

    def __init__(self, code: str, reason: str, device: str = "", verb: str = "") -> None:
        self.code, self.reason, self.device, self.verb = str(code), reason, device, verb
        who = f"{device} refused {verb}: " if device else ""
        super().__init__(f"{who}{self.code}: {reason}")

    @classmethod
    def from_reply(cls, error: ErrorReply, verb: str) -> CommandError:
        return cls(error.code, error.reason, error.device, verb)


def format_seconds(value: float) -> str:
    """A duration for a message: one decimal from 1 s, three significant digits below."""
    return f"{value:.1f}" if value >= 1.0 else f"{value:.3g}"
