"""Serving commands: `Served` queryables, each verb on its own worker lane.

Served commands run on a worker thread per verb, never on the dispatch thread, and a
request whose deadline passed before it started is refused rather than executed late.
Each lane holds at most `MAX_PENDING` requests: beyond that a query is answered ``busy``
at once, so a burst of queries costs neither memory nor the place of a later, legitimate
one. A request above `MAX_PAYLOAD_BYTES` is refused unread. A handler's unexpected
exception is logged here with its traceback and answered ``internal`` with a reference to
that log line, never with the exception's text, which stays on this host.
"""

from __future__ import annotations

import contextlib
import logging
import queue as queue_module
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from cell.bus.drops import MAX_PAYLOAD_BYTES, OVERFLOW, OVERSIZED, UNDECODABLE, Drops
from cell.bus.errors import CommandError
from cell.protocol import (
    MAX_TEXT,
    ErrorCode,
    ErrorReply,
    ProtocolVersionError,
    decode,
    decode_deadline,
    encode,
    parse_key,
)

if TYPE_CHECKING:
    from cell.bus.session import Bus

__all__ = [
    "DEFAULT_DEADLINE_S",
    "MAX_DEADLINE_S",
    "MAX_PENDING",
    "CommandContext",
    "CommandHandler",
    "Lane",
    "Served",
]

log = logging.getLogger(__name__)

MAX_PENDING = 16
"""Requests of one verb that may wait for their turn; more are answered ``busy``."""
DEFAULT_DEADLINE_S = 60.0
"""The deadline of a query that carries none (this project's clients always send one)."""
MAX_DEADLINE_S = 600.0
"""A longer deadline is cut to this: no request holds a lane longer."""

Req = TypeVar("Req", bound=BaseModel)


class Lane:
    """One daemon thread running submitted calls in order, off zenoh's threads.

    Daemon, so that a handler stuck in a device call cannot hold the process
    at exit once the session is closed.
    """

    def __init__(self, name: str) -> None:
        self._jobs: queue_module.SimpleQueue[Callable[[], None] | None] = queue_module.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        self._jobs.put(job)

    @property
    def pending(self) -> int:
        """Jobs submitted and not yet started."""
        return self._jobs.qsize()

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job()
            except Exception:
                log.exception("%s: a job raised", self._thread.name)
            del job  # a finished job's query is not held until the next one arrives

    def close(self, timeout_s: float = 1.0) -> None:
        self._jobs.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)


@dataclass(frozen=True)
class CommandContext:
    """What a command handler knows besides its request."""

    key: str
    device: str
    verb: str
    received_at: float  # time.monotonic() on arrival
    deadline: float | None  # time.monotonic() by which the querier wants the reply

    def remaining_s(self) -> float | None:
        """Seconds until the querier gives up, or None when it sent no deadline."""
        return None if self.deadline is None else self.deadline - time.monotonic()

    @property
    def expired(self) -> bool:
        return self.deadline is not None and time.monotonic() >= self.deadline


CommandHandler = Callable[[Req, CommandContext], BaseModel]


class Served(Generic[Req]):
    """A queryable whose queries run ``handler`` on their own worker thread.

    The handler returns the reply message or raises `CommandError`; any other
    exception becomes ``internal``. Either way the querier gets an answer.
    Queries of one verb run one at a time, in arrival order; other verbs
    (``stop`` while a ``move_l`` runs) have their own threads and are not held up.
    At most ``max_pending`` wait; more are answered ``busy`` at once.
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        request_model: type[Req],
        handler: CommandHandler[Req],
        reply_model: type[BaseModel] | None = None,
        max_pending: int = MAX_PENDING,
    ) -> None:
        self.key = key
        self._model = request_model
        self._reply_model = reply_model
        self._handler = handler
        self._reader = bus.name
        self._max_pending = max_pending
        self.drops = Drops(bus.name, key)
        self._bus_readers = bus._readers
        self._bus_readers.append(self.drops)
        try:
            parsed = parse_key(key)
            self._device = str(parsed.device) if parsed.device else bus.name
            self._verb = f"cmd/{parsed.verb}" if parsed.verb else key
        except ValueError:
            self._device, self._verb = bus.name, key
        self._lane = Lane(f"{self._device} {self._verb}")
        self._queryable = bus.session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload
        size = 0 if payload is None else len(payload)
        if size > MAX_PAYLOAD_BYTES:
            self.drops.add(OVERSIZED, f"{size} bytes")
            self._refuse_now(
                query,
                ErrorCode.BAD_REQUEST,
                f"a request of {size} bytes is above the limit of {MAX_PAYLOAD_BYTES}",
            )
            return
        pending = self._lane.pending
        if pending >= self._max_pending:
            self.drops.add(OVERFLOW, f"{pending} requests already wait")
            self._refuse_now(
                query,
                ErrorCode.BUSY,
                f"{self._verb} has {pending} requests waiting already; try again later",
            )
            return
        attachment = query.attachment
        remaining = decode_deadline(None if attachment is None else attachment.to_bytes())
        remaining = DEFAULT_DEADLINE_S if remaining is None else remaining
        now = time.monotonic()
        context = CommandContext(
            key=self.key,
            device=self._device,
            verb=self._verb,
            received_at=now,
            deadline=now + min(max(remaining, 0.0), MAX_DEADLINE_S),
        )
        self._lane.submit(lambda: self._answer(query, context))

    def _refuse_now(self, query: zenoh.Query, code: str, reason: str) -> None:
        """Answer on zenoh's thread: nothing is queued for a request refused unread."""
        try:
            with query:
                self._reply_err(query, code, reason)
        except zenoh.ZError as exc:
            log.debug("%s %s: could not refuse: %s", self._device, self._verb, exc)

    def _reply_err(self, query: zenoh.Query, code: str, reason: str) -> None:
        if len(reason) > MAX_TEXT:  # a refusal that quotes its garbage at length is cut
            reason = reason[: MAX_TEXT - 1] + "…"
        error = ErrorReply(device=self._device, code=code, reason=reason)
        query.reply_err(encode(error))

    def _answer(self, query: zenoh.Query, context: CommandContext) -> None:
        with query:
            try:
                self._run(query, context)
            except zenoh.ZError as exc:  # the session closed, or the querier is gone
                log.warning("%s %s: could not reply: %s", self._device, self._verb, exc)

    def _run(self, query: zenoh.Query, context: CommandContext) -> None:
        if context.expired:
            self._reply_err(
                query,
                ErrorCode.EXPIRED,
                f"{self._verb} reached the front of the queue after its deadline and was "
                "not executed",
            )
            return
        payload = query.payload
        try:
            request = decode(
                b"" if payload is None else payload.to_bytes(),
                self._model,
                key=self.key,
                source=f"a querier of {self._device} {self._verb}",
                reader=self._device,
            )
        except ProtocolVersionError as exc:
            self.drops.add(UNDECODABLE, str(exc))
            self._reply_err(query, ErrorCode.PROTOCOL, str(exc))
            return
        except ValueError as exc:
            self.drops.add(UNDECODABLE, str(exc))
            self._reply_err(query, ErrorCode.BAD_REQUEST, str(exc))
            return
        try:
            reply = self._handler(request, context)
        except CommandError as exc:
            self._reply_err(query, exc.code, exc.reason)
        except Exception:
            self._reply_err(query, ErrorCode.INTERNAL, self._internal("handler raised"))
        else:
            if self._reply_model is not None and not isinstance(reply, self._reply_model):
                log.error(
                    "%s %s: the handler returned %s, not %s",
                    self._device,
                    self._verb,
                    type(reply).__name__,
                    self._reply_model.__name__,
                )
                self._reply_err(query, ErrorCode.INTERNAL, self._internal("wrong reply"))
                return
            query.reply(self.key, encode(reply))

    def _internal(self, what: str) -> str:
        """Log the traceback here; the reason sent to the querier names only the log line."""
        reference = secrets.token_hex(3)
        log.error("%s %s: %s (ref %s)", self._device, self._verb, what, reference, exc_info=True)
        return (
            f"internal error in {self._device} {self._verb} (ref {reference}): the agent "
            "logged it; see its log"
        )

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._queryable.undeclare()
        self._lane.close()
        with contextlib.suppress(ValueError):
            self._bus_readers.remove(self.drops)
