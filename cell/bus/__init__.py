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

One concept per module, as rclpy has them: `errors`, `qos`, `config` (zenoh configs,
TLS from a cell's keys, plain TCP only on loopback, and `open_session`), `acl` (the
router's access control from `cell.protocol.access`), `publisher`, `subscription`
(`Latest`, `Queue`), `client` (queries), `service` (served commands and their worker
lanes), `liveliness` and `session` (`Bus`).
"""

from __future__ import annotations

from cell.bus.config import (
    DEFAULT_KEYS_DIR,
    DEPLOY_ROLES,
    Auth,
    BusOptions,
    KeyFiles,
    Tls,
    check_keys,
    deploy_config,
    free_endpoint,
    is_loopback,
    is_secure,
    key_files,
    make_config,
    open_session,
    transport_summary,
)
from cell.bus.errors import (
    BusClosedError,
    BusConfigError,
    BusError,
    CommandError,
    DeadlineError,
    QueryCancelledError,
    QueueOverflowError,
    ReplyConflictError,
)
from cell.bus.liveliness import AliveWatch
from cell.bus.publisher import Publisher
from cell.bus.qos import COMMAND, ESTOP, EVENT, STREAM, Qos
from cell.bus.service import CommandContext, CommandHandler, Served
from cell.bus.session import Bus
from cell.bus.subscription import Latest, Queue

__all__ = [
    "COMMAND",
    "DEFAULT_KEYS_DIR",
    "DEPLOY_ROLES",
    "ESTOP",
    "EVENT",
    "STREAM",
    "AliveWatch",
    "Auth",
    "Bus",
    "BusClosedError",
    "BusConfigError",
    "BusError",
    "BusOptions",
    "CommandContext",
    "CommandError",
    "CommandHandler",
    "DeadlineError",
    "KeyFiles",
    "Latest",
    "Publisher",
    "Qos",
    "QueryCancelledError",
    "Queue",
    "QueueOverflowError",
    "ReplyConflictError",
    "Served",
    "Tls",
    "check_keys",
    "deploy_config",
    "free_endpoint",
    "is_loopback",
    "is_secure",
    "key_files",
    "make_config",
    "open_session",
    "transport_summary",
]
