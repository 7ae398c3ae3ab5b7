"""Where a measurement comes from: the session holding the tracker's token, and its stream.

Zenoh tells a querier which session sent a reply (``Reply.replier_id``, the session's
zenoh id) but nothing about who published a sample (``Sample.source_info`` is whatever
the publisher claims) or declared a liveliness token. The router knows both for tokens:
its admin space lists, for each token key, the sessions holding one
(``@/<router>/router/token/<key>``). So a measurement counts only when

1. exactly one session holds the tracker's liveliness token (`token_holders`), and the
   reply came from that session;
2. it is the only reply (`cell.bus.Client.query_sole`): a second answer, before or after
   the right one, refuses the measurement;
3. it agrees with the tracker's state stream (`check_against_stream`): the ok samples the
   stream showed in the measurement's window average to the measurement's mean (to
   floating point when all of them arrived), none of its samples predates the request,
   no sequence number appears twice with different readings, and the stream reached the
   window's last sample.

With mutual TLS the router's access control adds what zenoh cannot tell a client: only
``tracker-t1``'s certificate may serve ``tracker/t1/cmd/*``, publish its stream or hold
its token. Without TLS (the simulated cell on loopback), 1 and 2 hold against any other
process using zenoh's API, since zenoh ids are unique on a router and ``replier_id`` is
set by the replying session; a process that builds its own zenoh messages can claim any
id, and one that forges both the stream and the reply while the real tracker is silent
goes undetected. Only TLS and the access control close those.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections import deque
from collections.abc import Sequence

import numpy as np
import zenoh

from cell.bus import Bus
from cell.protocol import DecodeError, TrackerMeasurement, TrackerSample, decode

__all__ = [
    "HISTORY",
    "StreamHistory",
    "check_against_stream",
    "token_holders",
]

HISTORY = 4096
"""Samples of the tracker's stream kept for the cross-check: 8 s at the ION's 512 Hz."""
MIN_SEEN = 0.5
"""The stream must have shown at least this share of a measurement's samples."""
SIGMAS = 6.0
"""Allowed gap between the stream's and the measurement's means, in standard errors of the
difference of a subset's mean from the whole's (about 0 when every sample arrived)."""
EXACT_M = 1e-9
EXACT_RAD = 1e-9


def token_holders(bus: Bus, key: str, timeout_s: float) -> list[str] | None:
    """The zenoh ids of the sessions holding a liveliness token on ``key``, by the router.

    None when no router answered for itself (a peer-to-peer session, a router without a
    readable admin space): who holds the token is then unknown. Only the router this
    session is connected to is believed, by its reply's ``replier_id``.
    """
    routers = {str(z) for z in bus.session.info.routers_zid()}
    if not routers:
        return None
    holders: list[str] = []
    answered = False
    with contextlib.suppress(zenoh.ZError):
        for reply in bus.session.get(f"@/*/router/token/{key}", timeout=timeout_s):
            ok = reply.ok
            if ok is None or reply.replier_id is None or str(reply.replier_id.zid) not in routers:
                continue
            try:
                table = json.loads(ok.payload.to_bytes())
            except ValueError:
                continue
            answered = True
            for session in (*table.get("clients", []), *table.get("peers", [])):
                if session not in holders:
                    holders.append(str(session))
    if not answered:
        # The router answers only for keys where a token exists: ask for any, to tell
        # "no holder" from "no admin space".
        with contextlib.suppress(zenoh.ZError):
            for reply in bus.session.get("@/*/router", timeout=timeout_s):
                replier = reply.replier_id
                if reply.ok is not None and replier is not None and str(replier.zid) in routers:
                    return []
        return None
    return holders


class StreamHistory:
    """The tracker's stream since a request, kept by zenoh in a ring, decoded on demand.

    `mark` drops what came before (a measurement's samples are all taken after its
    request) and returns the device time of the newest sample; `update` decodes what came
    since. Undecodable payloads are counted and skipped.
    """

    def __init__(self, bus: Bus, key: str, capacity: int = HISTORY) -> None:
        self.key = key
        self._reader = bus.name
        self._samples: deque[TrackerSample] = deque(maxlen=capacity)
        self.undecodable = 0
        self._subscriber = bus.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))

    def _drain(self) -> list[zenoh.Sample]:
        raw: list[zenoh.Sample] = []
        with contextlib.suppress(zenoh.ZError):
            while (sample := self._subscriber.try_recv()) is not None:
                raw.append(sample)
        return raw

    def _decode(self, sample: zenoh.Sample) -> TrackerSample | None:
        try:
            return decode(
                sample.payload.to_bytes(),
                TrackerSample,
                key=str(sample.key_expr),
                reader=self._reader,
            )
        except (DecodeError, ValueError):
            self.undecodable += 1
            return None

    def mark(self) -> float | None:
        """Forget everything so far; the device time of the newest sample, or None."""
        raw = self._drain()
        newest = self._samples[-1] if self._samples else None
        for sample in reversed(raw):  # only the newest that decodes is needed
            decoded = self._decode(sample)
            if decoded is not None:
                newest = decoded
                break
        self._samples.clear()
        return None if newest is None else newest.t_s

    def update(self) -> list[TrackerSample]:
        """Take what arrived since the last call; every sample since `mark`, oldest first."""
        for sample in self._drain():
            decoded = self._decode(sample)
            if decoded is not None:
                self._samples.append(decoded)
        return list(self._samples)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()


def _position_gap(a: TrackerMeasurement, b: TrackerMeasurement) -> float:
    pa = a.T_world_reflector.position_m if a.T_world_reflector is not None else a.position_m
    pb = b.T_world_reflector.position_m if b.T_world_reflector is not None else b.position_m
    if pa is None or pb is None:
        return math.inf
    return float(np.linalg.norm(np.subtract(pa, pb)))


def _rotation_gap(a: TrackerMeasurement, b: TrackerMeasurement) -> float:
    if a.T_world_reflector is None or b.T_world_reflector is None:
        return 0.0 if a.T_world_reflector is b.T_world_reflector else math.inf
    ra = a.T_world_reflector.to_pose().rotation
    rb = b.T_world_reflector.to_pose().rotation
    return float((ra.inv() * rb).magnitude())  # stable near 0, unlike 2·acos(|q_a·q_b|)


def check_against_stream(
    measurement: TrackerMeasurement,
    stream: Sequence[TrackerSample],
    *,
    requested_after_t_s: float | None,
) -> str | None:
    """Why ``measurement`` disagrees with the tracker's ``stream``, or None when it agrees.

    ``stream`` holds the samples the stream showed, oldest first; ``requested_after_t_s``
    is the device time of the newest of them when the measurement was requested (its
    samples must all be later). Only ok samples of the measurement's target between its
    ``t_first_s`` and ``t_last_s`` are compared.
    """
    n = measurement.n
    if n == 0 or measurement.t_first_s is None or measurement.t_last_s is None:
        return None  # no reading: nothing to take from it (the client refuses it anyway)
    t_first, t_last = measurement.t_first_s, measurement.t_last_s
    if requested_after_t_s is not None and t_first <= requested_after_t_s:
        return (
            f"its first sample (t={t_first:.4f} s) is not later than the stream's newest "
            f"sample when it was requested (t={requested_after_t_s:.4f} s): an old window"
        )
    if not stream or stream[-1].t_s < t_last:
        newest = f"t={stream[-1].t_s:.4f} s" if stream else "no sample"
        return (
            f"its window ends at t={t_last:.4f} s, beyond the stream's newest sample "
            f"({newest}): samples the stream never showed"
        )
    by_seq: dict[int, TrackerSample] = {}
    for sample in stream:
        other = by_seq.setdefault(sample.seq, sample)
        if other != sample and t_first <= sample.t_s <= t_last:
            return (
                f"sequence number {sample.seq} appears twice on the stream with different "
                "readings: a second publisher on the tracker's stream"
            )
    window = [
        s
        for s in stream
        if s.status == "ok" and s.target == measurement.target and t_first <= s.t_s <= t_last
    ]
    window = list({s.seq: s for s in window}.values())
    m = len(window)
    if m > n:
        return f"the stream shows {m} ok samples in its window, it says it averaged {n}"
    if m < max(1, math.ceil(MIN_SEEN * n)):
        return (
            f"the stream showed {m} of its {n} samples (t={t_first:.4f}..{t_last:.4f} s): "
            "too few to check it"
        )
    seen = TrackerMeasurement.from_samples(window)
    share = math.sqrt(max(0.0, 1.0 / m - 1.0 / n))
    gap_p, gap_r = _position_gap(measurement, seen), _rotation_gap(measurement, seen)
    # The spread of the samples seen, or the tracker's own 1σ when a few samples show less;
    # never the measurement's claim.
    spread_p = max(seen.std_position_m, *(s.sigma_position_m or 0.0 for s in window))
    spread_r = max(seen.std_rotation_rad, *(s.sigma_rotation_rad or 0.0 for s in window))
    limit_p = EXACT_M + SIGMAS * spread_p * share
    limit_r = EXACT_RAD + SIGMAS * spread_r * share
    if gap_p > limit_p or gap_r > limit_r:
        return (
            f"its mean is {gap_p * 1e6:.1f} µm and {gap_r:.2g} rad from the mean of the "
            f"{m} of its {n} samples the stream showed (allowed {limit_p * 1e6:.2g} µm, "
            f"{limit_r:.2g} rad)"
        )
    return None
