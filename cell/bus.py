"""A thin typed layer over a zenoh session: config, publish, subscribe, query, serve, liveliness.

It hides no zenoh feature (``Bus.session`` is the zenoh session itself); it
only saves every agent and client from repeating the same care:

- Sessions open from a standard zenoh JSON5 file plus overrides, and close
  cleanly: everything declared through the `Bus` is undeclared first, so the
  process never hangs at exit.
- Quality of service is chosen per use (`STREAM`, `EVENT`, `COMMAND`,
  `ESTOP`). Commands, replies, events and the e-stop use BLOCK. State streams
  use DROP on purpose: they are read latest-wins, a dropped sample is
  superseded by the next one a period later, and a stalled consumer must
  never stall the publishing agent or the router for everyone else.
  `cell bench bus` checks that DROP loses nothing at the cell's rates.
- Subscriptions never block zenoh's dispatch threads: the zenoh callback only
  copies the raw payload and hands it over; decoding happens in the reader's
  thread. `Latest` keeps one value (a ring of one: a slow reader always sees
  the newest sample), `Queue` keeps every sample in order up to a bound and
  reports an overflow instead of losing silently.
- Queries have deadlines and retry while nothing answers (right after
  connecting a query can reach no queryable at all); a refusal comes back as
  `CommandError` with the agent's reason, silence as `DeadlineError`.
- Served commands run on a worker thread per verb, never on the dispatch
  thread, and a request whose deadline passed before it started is refused
  rather than executed late.
- Liveliness: an agent declares its token; watchers get appear/vanish calls
  on one callback thread per bus, in order, and can wait for a device.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import queue as queue_module
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from cell.protocol import (
    DeviceId,
    ErrorCode,
    ErrorReply,
    Keys,
    Message,
    ProtocolVersionError,
    command,
    decode,
    decode_deadline,
    describe_source,
    encode,
    encode_deadline,
    parse_key,
)

__all__ = [
    "COMMAND",
    "ESTOP",
    "EVENT",
    "STREAM",
    "AliveWatch",
    "Auth",
    "Bus",
    "BusClosedError",
    "BusConfigError",
    "BusError",
    "CommandContext",
    "CommandError",
    "CommandHandler",
    "DeadlineError",
    "Latest",
    "Publisher",
    "Qos",
    "QueryCancelledError",
    "Queue",
    "QueueOverflowError",
    "Served",
    "Tls",
    "deploy_config",
    "free_endpoint",
    "make_config",
    "open_session",
]

log = logging.getLogger(__name__)

M = TypeVar("M", bound=BaseModel)
Req = TypeVar("Req", bound=BaseModel)
T = TypeVar("T")


# -- errors -----------------------------------------------------------------------------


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


# -- quality of service -----------------------------------------------------------------


@dataclass(frozen=True)
class Qos:
    """Congestion control, priority and express flag of a publication or query."""

    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool = False


STREAM = Qos(zenoh.CongestionControl.DROP, zenoh.Priority.DATA)
"""State streams (tracker samples, robot state, process image, sim truth): latest wins."""
EVENT = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA)
"""Device and controller events: every one matters."""
COMMAND = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH)
"""Command queries (their replies follow the query's QoS)."""
ESTOP = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME, express=True)
"""The e-stop: highest priority, sent at once without batching."""


# -- configuration ----------------------------------------------------------------------


@dataclass(frozen=True)
class Tls:
    """TLS files (``transport/link/tls``); ``mutual`` turns on mTLS on this side.

    The certificate and key serve both for listening and for connecting; with
    ``mutual`` the connecting side presents them too (zenoh's ``enable_mtls``),
    without which it presents no certificate.
    """

    root_ca_certificate: Path
    certificate: Path | None = None
    private_key: Path | None = None
    mutual: bool = False


@dataclass(frozen=True)
class Auth:
    """User/password authentication (``transport/auth/usrpwd``).

    A connecting side gives ``user`` and ``password``; a router checks them
    against ``dictionary_file`` (lines of ``user:password``). A wrong password
    makes `open_session` time out rather than say so (zenoh 1.10).
    """

    user: str | None = None
    password: str | None = None
    dictionary_file: Path | None = None


def _zenoh_message(exc: Exception) -> str:
    """The zenoh error without the Rust source location it appends."""
    text = str(exc)
    cut = text.rfind(" at /")
    return text[:cut] if cut > 0 else text


def _insert(config: zenoh.Config, key: str, value: Any, origin: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        message = f"{origin}: cannot set {key} = {value!r}: {_zenoh_message(exc)}"
        raise BusConfigError(message) from None


def _existing_file(path: Path | str, what: str) -> str:
    file = Path(path)
    if not file.is_file():
        raise BusConfigError(f"{what} {file}: no such file")
    return str(file)


def make_config(
    config_file: str | Path | None = None,
    *,
    mode: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    lease_s: float | None = None,
    multicast_scouting: bool | None = None,
    tls: Tls | None = None,
    auth: Auth | None = None,
    options: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh config from a standard JSON5 file (or zenoh's defaults) with overrides.

    ``listen`` and ``connect`` replace the file's endpoints. ``lease_s`` sets
    ``transport/link/tx/lease``: the lease this side announces, which is how
    long a frozen process takes to be noticed by everyone else, so each agent
    sets its own. ``options`` inserts any other zenoh key (``"a/b/c": value``).
    """
    if config_file is not None:
        file = _existing_file(config_file, "zenoh config")
        try:
            config = zenoh.Config.from_file(file)
        except zenoh.ZError as exc:
            message = f"{file}: not a valid zenoh config: {_zenoh_message(exc)}"
            raise BusConfigError(message) from None
        origin = file
    else:
        config, origin = zenoh.Config(), "zenoh config"
    if mode is not None:
        if mode not in ("peer", "client", "router"):
            raise BusConfigError(f"mode {mode!r} is not one of peer, client, router")
        _insert(config, "mode", mode, origin)
    if listen is not None:
        _insert(config, "listen/endpoints", list(listen), origin)
    if connect is not None:
        _insert(config, "connect/endpoints", list(connect), origin)
    if lease_s is not None:
        if not lease_s > 0:
            raise BusConfigError(f"lease_s must be positive, got {lease_s}")
        _insert(config, "transport/link/tx/lease", max(1, round(lease_s * 1000)), origin)
    if multicast_scouting is not None:
        _insert(config, "scouting/multicast/enabled", multicast_scouting, origin)
    if tls is not None:
        tls_config: dict[str, Any] = {
            "root_ca_certificate": _existing_file(tls.root_ca_certificate, "TLS root CA"),
            "enable_mtls": tls.mutual,
        }
        if tls.certificate is not None:
            cert = _existing_file(tls.certificate, "TLS certificate")
            tls_config["listen_certificate"] = tls_config["connect_certificate"] = cert
        if tls.private_key is not None:
            key = _existing_file(tls.private_key, "TLS private key")
            tls_config["listen_private_key"] = tls_config["connect_private_key"] = key
        for name, value in tls_config.items():
            _insert(config, f"transport/link/tls/{name}", value, origin)
    if auth is not None:
        if auth.user is not None:
            _insert(config, "transport/auth/usrpwd/user", auth.user, origin)
        if auth.password is not None:
            _insert(config, "transport/auth/usrpwd/password", auth.password, origin)
        if auth.dictionary_file is not None:
            dictionary = _existing_file(auth.dictionary_file, "usrpwd dictionary")
            _insert(config, "transport/auth/usrpwd/dictionary_file", dictionary, origin)
    for key, value in (options or {}).items():
        _insert(config, key, value, origin)
    return config


DEPLOY_ROLES = ("router", "tracker", "robot", "plc", "module", "controller", "dashboard")


def deploy_config(role: str) -> Path:
    """The shipped zenoh config of ``role`` (``deploy/<role>.json5``), from any directory.

    The files live in the repository's ``deploy/`` and ship in the package as
    ``cell/data/deploy`` (a link to it), so an installed ``cell`` finds them too.
    """
    if role not in DEPLOY_ROLES:
        raise BusConfigError(
            f"no deploy config for {role!r}: expected one of {', '.join(DEPLOY_ROLES)}"
        )
    return Path(str(resources.files("cell.data").joinpath("deploy", f"{role}.json5")))


def free_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` with a port that was free a moment ago, for tests and launchers.

    The port is found by binding port 0 and releasing it, so another process
    may take it in between; listen on it at once.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        port = probe.getsockname()[1]
    return f"tcp/{host}:{port}"


def open_session(
    config_file: str | Path | None = None,
    *,
    cell_id: str = "lab",
    name: str = "cell",
    mode: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    lease_s: float | None = None,
    multicast_scouting: bool | None = None,
    tls: Tls | None = None,
    auth: Auth | None = None,
    options: Mapping[str, Any] | None = None,
) -> Bus:
    """Open a zenoh session as a `Bus` for cell ``cell_id``; use it as a context manager.

    ``name`` says who this side is (``controller``, ``robot/r1``); it appears
    in error messages. The other arguments are those of `make_config`.
    """
    config = make_config(
        config_file,
        mode=mode,
        listen=listen,
        connect=connect,
        lease_s=lease_s,
        multicast_scouting=multicast_scouting,
        tls=tls,
        auth=auth,
        options=options,
    )
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        mode_used = json.loads(config.get_json("mode")) or "peer"
        endpoints = json.loads(config.get_json("connect/endpoints")) or json.loads(
            config.get_json("listen/endpoints")
        )
        hint = " (with usrpwd a wrong password also shows as a timeout)" if auth else ""
        raise BusConfigError(
            f"{name}: cannot open a zenoh session ({mode_used}, endpoints {endpoints}): "
            f"{_zenoh_message(exc)}; is the router running and reachable?{hint}"
        ) from exc
    return Bus(session, cell_id=cell_id, name=name)


# -- worker threads ---------------------------------------------------------------------


class _Lane:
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

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job()
            except Exception:
                log.exception("%s: a job raised", self._thread.name)

    def close(self, timeout_s: float = 1.0) -> None:
        self._jobs.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)


# -- publishing -------------------------------------------------------------------------


class Publisher:
    """A declared zenoh publisher on one key that encodes messages."""

    def __init__(self, bus: Bus, key: str, qos: Qos) -> None:
        self.key = key
        self._publisher = bus.session.declare_publisher(
            key,
            congestion_control=qos.congestion_control,
            priority=qos.priority,
            express=qos.express,
        )

    def put(self, message: BaseModel) -> None:
        self._publisher.put(encode(message))

    @property
    def matched(self) -> bool:
        """Whether any subscriber matches the key now (zenoh's matching status)."""
        return self._publisher.matching_status.matching

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._publisher.undeclare()


# -- subscribing ------------------------------------------------------------------------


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
                    f"no sample{newer} on {self.key} within {_seconds(timeout_s)} s"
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
            raise DeadlineError(f"no sample on {self.key} within {_seconds(timeout_s)} s") from None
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


# -- serving commands -------------------------------------------------------------------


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
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        request_model: type[Req],
        handler: CommandHandler[Req],
        reply_model: type[BaseModel] | None = None,
    ) -> None:
        self.key = key
        self._model = request_model
        self._reply_model = reply_model
        self._handler = handler
        self._reader = bus.name
        try:
            parsed = parse_key(key)
            self._device = str(parsed.device) if parsed.device else bus.name
            self._verb = f"cmd/{parsed.verb}" if parsed.verb else key
        except ValueError:
            self._device, self._verb = bus.name, key
        self._lane = _Lane(f"{self._device} {self._verb}")
        self._queryable = bus.session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        attachment = query.attachment
        remaining = decode_deadline(None if attachment is None else attachment.to_bytes())
        now = time.monotonic()
        context = CommandContext(
            key=self.key,
            device=self._device,
            verb=self._verb,
            received_at=now,
            deadline=None if remaining is None else now + remaining,
        )
        self._lane.submit(lambda: self._answer(query, context))

    def _reply_err(self, query: zenoh.Query, code: str, reason: str) -> None:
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
            self._reply_err(query, ErrorCode.PROTOCOL, str(exc))
            return
        except ValueError as exc:
            self._reply_err(query, ErrorCode.BAD_REQUEST, str(exc))
            return
        try:
            reply = self._handler(request, context)
        except CommandError as exc:
            self._reply_err(query, exc.code, exc.reason)
        except Exception as exc:
            log.exception("%s %s: handler raised", self._device, self._verb)
            self._reply_err(query, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
        else:
            if self._reply_model is not None and not isinstance(reply, self._reply_model):
                wrong = f"the handler returned {type(reply).__name__}, not "
                self._reply_err(query, ErrorCode.INTERNAL, wrong + self._reply_model.__name__)
                return
            query.reply(self.key, encode(reply))

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._queryable.undeclare()
        self._lane.close()


# -- liveliness -------------------------------------------------------------------------


class _Token:
    def __init__(self, token: zenoh.LivelinessToken) -> None:
        self._token = token

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._token.undeclare()


class AliveWatch:
    """Which devices hold a liveliness token, with appear/vanish callbacks.

    Callbacks run on the bus's callback thread, in order, so they may block
    briefly (send a stop) without holding up zenoh. A killed process vanishes
    within milliseconds; a frozen one when its own lease runs out.
    """

    def __init__(
        self,
        bus: Bus,
        on_appear: Callable[[DeviceId], None] | None = None,
        on_vanish: Callable[[DeviceId], None] | None = None,
        key: str | None = None,
    ) -> None:
        self.key = key or bus.keys.alive_all()
        self._bus = bus
        self._on_appear, self._on_vanish = on_appear, on_vanish
        self._alive: set[DeviceId] = set()
        self._cond = threading.Condition()
        self._subscriber = bus.session.liveliness().declare_subscriber(
            self.key, self._on_sample, history=True
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            device = parse_key(str(sample.key_expr)).device
        except ValueError:
            return
        if device is None:
            return
        appeared = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            if appeared:
                self._alive.add(device)
            else:
                self._alive.discard(device)
            self._cond.notify_all()
        callback = self._on_appear if appeared else self._on_vanish
        if callback is not None:
            self._bus._callback_lane().submit(lambda: callback(device))

    def alive(self) -> frozenset[DeviceId]:
        with self._cond:
            return frozenset(self._alive)

    def is_alive(self, device: DeviceId) -> bool:
        with self._cond:
            return device in self._alive

    def wait_for(self, device: DeviceId, timeout_s: float) -> None:
        """Return once ``device`` holds a token; raise `DeadlineError` after ``timeout_s``."""
        self._wait(device, True, timeout_s)

    def wait_gone(self, device: DeviceId, timeout_s: float) -> None:
        """Return once ``device`` holds no token; raise `DeadlineError` after ``timeout_s``."""
        self._wait(device, False, timeout_s)

    def _wait(self, device: DeviceId, present: bool, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (device in self._alive) != present:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    state = "appear on" if present else "leave"
                    raise DeadlineError(
                        f"{device} did not {state} the bus within {_seconds(timeout_s)} s "
                        f"(liveliness token {self._bus.keys.alive(device)})"
                    )
                self._cond.wait(remaining)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()


# -- the bus ----------------------------------------------------------------------------


def _seconds(value: float) -> str:
    return f"{value:.1f}" if value >= 1.0 else f"{value:.3g}"


class Bus:
    """A zenoh session with the cell's keys, typed messages and clean closing.

    Everything declared through it is undeclared by `close` (or leaving the
    ``with`` block), before the session closes.
    """

    def __init__(self, session: zenoh.Session, *, cell_id: str, name: str) -> None:
        self.session = session
        self.keys = Keys(cell_id)
        self.name = name
        self._owned: list[Any] = []
        self._lock = threading.Lock()
        self._callbacks: _Lane | None = None
        self._watch: AliveWatch | None = None
        self._closed = False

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
            item.close()  # type: ignore[attr-defined]
            raise BusClosedError(f"{self.name}: the bus is closed")
        return item

    def _callback_lane(self) -> _Lane:
        with self._lock:
            if self._callbacks is None:
                self._callbacks = _Lane(f"{self.name} callbacks")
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
    def latest(self, key: str, model: type[M]) -> Latest[M]:
        return self._own(lambda: Latest(self, key, model))

    def queue(self, key: str, model: type[M], capacity: int = 10_000) -> Queue[M]:
        return self._own(lambda: Queue(self, key, model, capacity))

    # query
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
            reply = next(iter(replies), None)
            if reply is None:  # finalised with no reply: no queryable took it, or cancelled
                if cancel is None or not cancel.is_cancelled:
                    time.sleep(min(backoff_s, max(0.0, deadline - time.monotonic())))
                backoff_s = min(backoff_s * 2, 0.05)
                continue
            return self._reply(reply, key, source, reply_model, timeout_s)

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
        text = f"no reply from {source} within {_seconds(timeout_s)} s"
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
        self._own(lambda: _Token(self.session.liveliness().declare_token(key)))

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
