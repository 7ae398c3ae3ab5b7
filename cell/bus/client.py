"""Querying: `query`, `query_all` and `call`, the client half of `Bus`.

Queries have deadlines and retry while nothing answers (right after connecting a query
can reach no queryable at all); a refusal comes back as `CommandError` with the agent's
reason, silence as `DeadlineError`.
"""

from __future__ import annotations

import contextlib
import time
from typing import TYPE_CHECKING, TypeVar

import zenoh
from pydantic import BaseModel

from cell.bus.errors import (
    CommandError,
    DeadlineError,
    QueryCancelledError,
    ReplyConflictError,
    format_seconds,
)
from cell.bus.qos import COMMAND, Qos
from cell.protocol import (
    DeviceId,
    ErrorCode,
    ErrorReply,
    Keys,
    Message,
    command,
    decode,
    describe_source,
    encode,
    encode_deadline,
    parse_key,
)

if TYPE_CHECKING:
    from cell.bus.liveliness import AliveWatch

__all__ = ["Client"]

M = TypeVar("M", bound=BaseModel)


class Client:
    """The querying methods of `Bus` (mixed into it): typed requests and replies with deadlines."""

    session: zenoh.Session
    keys: Keys
    name: str
    _watch: AliveWatch | None

    def query(
        self,
        key: str,
        request: BaseModel,
        reply_model: type[M],
        timeout_s: float,
        qos: Qos = COMMAND,
        cancel: zenoh.CancellationToken | None = None,
    ) -> M:
        """Send ``request`` to the queryable on ``key`` and return its typed reply.

        Retries while no queryable answers at all (right after connecting,
        before routes exist) until ``timeout_s`` has passed, then raises
        `DeadlineError`. A ``reply_err`` raises `CommandError`. A query
        that reached a queryable is never sent twice. Cancelling ``cancel`` (from
        another thread, e.g. when the device vanishes) ends the wait at once with
        `QueryCancelledError`.
        """
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        source = describe_source(key)
        deadline = time.monotonic() + timeout_s
        payload = encode(request)
        backoff_s = 0.002
        while True:
            remaining = deadline - time.monotonic()
            if cancel is not None and cancel.is_cancelled:
                raise QueryCancelledError(f"query to {source} cancelled")
            if remaining <= 0:
                raise DeadlineError(self._no_reply(key, source, timeout_s))
            try:
                replies = self.session.get(
                    key,
                    payload=payload,
                    attachment=encode_deadline(remaining),
                    timeout=remaining,
                    congestion_control=qos.congestion_control,
                    priority=qos.priority,
                    express=qos.express,
                    cancellation_token=cancel,
                )
            except zenoh.ZError:
                if cancel is not None and cancel.is_cancelled:  # cancelled as it was sent
                    raise QueryCancelledError(f"query to {source} cancelled") from None
                raise
            reply = next(iter(replies), None)
            if reply is None:  # finalised with no reply: no queryable took it, or cancelled
                if cancel is None or not cancel.is_cancelled:
                    time.sleep(min(backoff_s, max(0.0, deadline - time.monotonic())))
                backoff_s = min(backoff_s * 2, 0.05)
                continue
            return self._reply(reply, key, source, reply_model, timeout_s)

    def query_sole(
        self,
        key: str,
        request: BaseModel,
        reply_model: type[M],
        timeout_s: float,
        qos: Qos = COMMAND,
        cancel: zenoh.CancellationToken | None = None,
    ) -> tuple[M, str | None]:
        """`query` a key that one session alone may answer; the reply and its session id.

        The query goes to every queryable on ``key`` (target ALL, no consolidation) and
        waits until all have answered (zenoh finalises the query) or the deadline, so that
        a second answer is seen, whether it comes before or after the right one: then
        `ReplyConflictError` names the sessions, and no reply is returned. The session id
        is zenoh's ``replier_id`` (what the replying session says it is; the router's
        access control makes it who it is).
        """
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        source = describe_source(key)
        deadline = time.monotonic() + timeout_s
        payload = encode(request)
        backoff_s = 0.002
        while True:
            remaining = deadline - time.monotonic()
            if cancel is not None and cancel.is_cancelled:
                raise QueryCancelledError(f"query to {source} cancelled")
            if remaining <= 0:
                raise DeadlineError(self._no_reply(key, source, timeout_s))
            replies = list(
                self.session.get(
                    key,
                    payload=payload,
                    attachment=encode_deadline(remaining),
                    timeout=remaining,
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    congestion_control=qos.congestion_control,
                    priority=qos.priority,
                    express=qos.express,
                    cancellation_token=cancel,
                )
            )
            if cancel is not None and cancel.is_cancelled:
                raise QueryCancelledError(f"query to {source} cancelled")
            answers = [r for r in replies if not _zenoh_timeout(r)]
            if len(answers) > 1:
                raise ReplyConflictError(key, [_replier(r) or "unknown" for r in answers])
            if answers:
                reply = answers[0]
                return self._reply(reply, key, source, reply_model, timeout_s), _replier(reply)
            if replies:  # only zenoh's own timeout: a queryable took it and never answered
                raise DeadlineError(self._no_reply(key, source, timeout_s))
            time.sleep(min(backoff_s, max(0.0, deadline - time.monotonic())))
            backoff_s = min(backoff_s * 2, 0.05)

    def query_all(
        self,
        key: str,
        request: BaseModel,
        reply_model: type[M],
        timeout_s: float,
        expected: int | None = None,
        qos: Qos = COMMAND,
    ) -> list[M | CommandError]:
        """Send ``request`` to every queryable on ``key`` and collect their answers.

        Each answer is the typed reply or the `CommandError` of a ``reply_err``. Returns
        once ``expected`` answers have come or every queryable reached has answered, or at
        ``timeout_s``. While none answers at all (routes not there yet) it retries, as
        `query` does.
        """
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        source = describe_source(key)
        deadline = time.monotonic() + timeout_s
        payload = encode(request)
        backoff_s = 0.002
        answers: list[M | CommandError] = []
        while not answers:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            replies = self.session.get(
                key,
                payload=payload,
                attachment=encode_deadline(remaining),
                timeout=remaining,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=qos.congestion_control,
                priority=qos.priority,
                express=qos.express,
            )
            for reply in replies:
                try:
                    answers.append(self._reply(reply, key, source, reply_model, timeout_s))
                except CommandError as exc:
                    answers.append(exc)
                except DeadlineError:
                    continue
                if expected is not None and len(answers) >= expected:
                    return answers
            if not answers:
                time.sleep(min(backoff_s, max(0.0, deadline - time.monotonic())))
                backoff_s = min(backoff_s * 2, 0.05)
        return answers

    def _no_reply(self, key: str, source: str, timeout_s: float) -> str:
        text = f"no reply from {source} within {format_seconds(timeout_s)} s"
        with contextlib.suppress(ValueError):
            device = parse_key(key).device
            if device is not None and self._watch is not None and not self._watch.is_alive(device):
                text += f" ({device} holds no liveliness token: is its agent running?)"
        return text

    def _reply(
        self, reply: zenoh.Reply, key: str, source: str, reply_model: type[M], timeout_s: float
    ) -> M:
        ok = reply.ok
        if ok is not None:
            return decode(ok.payload.to_bytes(), reply_model, key=key, reader=self.name)
        err = reply.err
        raw = b"" if err is None else err.payload.to_bytes()
        verb = source.partition(" ")[2] or key
        try:
            error = decode(raw, ErrorReply, key=key, reader=self.name)
        except ValueError:
            if raw == b"Timeout":  # zenoh's own reply when the queryable did not answer in time
                raise DeadlineError(self._no_reply(key, source, timeout_s)) from None
            text = raw.decode("utf-8", "replace")
            raise CommandError(ErrorCode.INTERNAL, text, source.partition(" ")[0], verb) from None
        raise CommandError.from_reply(error, verb)

    def call(
        self,
        device: DeviceId,
        verb: str,
        request: BaseModel,
        timeout_s: float,
        cancel: zenoh.CancellationToken | None = None,
    ) -> Message:
        """`query` a device's command by kind and verb, typed by `cell.protocol.COMMANDS`."""
        spec = command(device.kind, verb)
        if not isinstance(request, spec.request):
            raise TypeError(
                f"{device.kind} {verb} takes a {spec.request.__name__}, "
                f"got {type(request).__name__}"
            )
        key = self.keys.cmd(device, verb)
        return self.query(key, request, spec.reply, timeout_s, cancel=cancel)


def _replier(reply: zenoh.Reply) -> str | None:
    """The zenoh session id of a reply's sender, as hex text, or None."""
    replier = reply.replier_id
    return None if replier is None else str(replier.zid)


def _zenoh_timeout(reply: zenoh.Reply) -> bool:
    """Whether ``reply`` is zenoh's own "Timeout" error, not an answer of a queryable."""
    err = reply.err
    return reply.ok is None and err is not None and err.payload.to_bytes() == b"Timeout"
