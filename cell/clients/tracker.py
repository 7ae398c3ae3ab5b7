"""The tracker proxy: the latest sample, windowed measurements, waiting out a beam break.

A measurement counts only from the tracker itself (`cell.clients.provenance`): the only
reply, from the session holding the tracker's liveliness token, and in agreement with the
tracker's own stream. Anything else raises `ProvenanceError` and is never returned.
"""

from __future__ import annotations

import time
from types import TracebackType

from cell.bus import (
    Bus,
    BusClosedError,
    CommandError,
    DeadlineError,
    Queue,
    QueueOverflowError,
    ReplyConflictError,
)
from cell.bus.drops import OVERSIZED, UNDECODABLE
from cell.clients.base import DEFAULT_STALE_S, DeviceClient
from cell.clients.errors import BeamBroken, DeviceError, ProvenanceError
from cell.clients.provenance import StreamHistory, check_against_stream, token_holders
from cell.protocol import (
    Ack,
    DeviceId,
    Empty,
    ErrorCode,
    SelectTarget,
    TrackerMeasure,
    TrackerMeasurement,
    TrackerSample,
    TrackerUncertainty,
)
from cell.uncertainty import TrackerModel

__all__ = ["BEAM_CODES", "STALE_S", "SampleRecording", "Tracker"]

STALE_S = 1.0
"""The tracker's stream is stale after this: it samples at 100 Hz or more, and says it is
stopped ten times a second. Watching the stream as well as the token catches a tracker
that is gone although its token is not (a second holder), in about this time."""
STREAM_CATCH_UP_S = STALE_S
"""How long a measurement may wait for the stream to show its window's last sample (the
reply can overtake the stream; a stream further behind is stale anyway)."""
HOLDERS_TIMEOUT_S = 1.0
RECORDING_CAPACITY = 200_000
"""Samples a recording holds unread: 33 min of a 100 Hz tracker, 13 min at 250 Hz."""

BEAM_CODES = frozenset(
    {
        ErrorCode.BEAM_BROKEN,
        ErrorCode.OUT_OF_ANGLE,
        ErrorCode.OUT_OF_RANGE,
        ErrorCode.ACQUIRING,
        ErrorCode.NO_TARGET,
        ErrorCode.STOPPED,
    }
)
"""Refusals of ``measure`` that mean: the tracker has no ok sample of the target."""


class Tracker(DeviceClient[TrackerSample]):
    """A laser tracker agent (LTD800 6DOF, FARO ION 3DOF)."""

    kind = "tracker"

    def __init__(self, bus: Bus, device: DeviceId, *, stale_after_s: float = DEFAULT_STALE_S):
        super().__init__(bus, device, stale_after_s=min(stale_after_s, STALE_S))
        self._history: StreamHistory | None = None

    def subscribe(self) -> None:
        super().subscribe()
        if self._history is None:
            self._history = StreamHistory(self.bus, self.bus.keys.state(self.device))

    def close(self) -> None:
        super().close()
        if self._history is not None:
            self._history.close()

    def latest(self) -> TrackerSample | None:
        """The newest sample (a latest-value stream: it never lags), or None before the first.

        Check its ``status``: a sample without a reading says why.
        """
        assert self._state is not None
        return self._state.latest()

    def measure(
        self,
        *,
        samples: int | None = None,
        window_s: float | None = None,
        min_samples: int = 1,
        timeout_s: float = 5.0,
    ) -> TrackerMeasurement:
        """The mean of ``samples`` ok samples, or of a ``window_s`` window, taken after now.

        Raises `BeamBroken` (its ``code`` is the tracker's status) when fewer than
        ``min_samples`` were ok, `DeviceRefused` when the deadline cut the window short,
        `ProvenanceError` when it is not the tracker's own (see the module).
        """
        request = TrackerMeasure(samples=samples, window_s=window_s, min_samples=min_samples)
        self._raise_if_gone()
        assert self._history is not None
        started = time.monotonic()
        speaker = self._speaker(min(HOLDERS_TIMEOUT_S, timeout_s))
        before = self._history.mark()
        remaining = max(timeout_s - (time.monotonic() - started), 0.001)
        try:
            result, replier = self._call_sole("measure", request, remaining)
        except ReplyConflictError as exc:
            raise ProvenanceError(
                self.name,
                "second_reply",
                f"measure: refused: {exc.repliers[0]} and {len(exc.repliers) - 1} other "
                f"session(s) answered ({', '.join(exc.repliers)}); only the tracker's session "
                "may: another process answers in the tracker's name",
            ) from None
        assert isinstance(result, TrackerMeasurement)
        if speaker is not None and replier != speaker:
            raise ProvenanceError(
                self.name,
                "impostor",
                f"measure: refused: the reply came from session {replier}, but {speaker} "
                f"holds the liveliness token of {self.name}",
            )
        if result.status != "ok" or result.n == 0:
            raise BeamBroken(self.name, result.status, f"measure: no ok sample ({result.status})")
        why = self._disagreement(result, before)
        if why is not None:
            raise ProvenanceError(
                self.name, "stream", f"measure: refused, it disagrees with the stream: {why}"
            )
        return result

    def _speaker(self, timeout_s: float) -> str | None:
        """The session holding the tracker's token, or None when the router does not say.

        Two holders are an impostor: `ProvenanceError`.
        """
        holders = token_holders(self.bus, self.bus.keys.alive(self.device), timeout_s)
        if holders is None or not holders:
            return None  # unknown (no admin space), or gone: the query says which
        if len(holders) > 1:
            raise ProvenanceError(
                self.name,
                "impostor",
                f"{len(holders)} sessions hold the liveliness token of {self.name} "
                f"({', '.join(holders)}): another process claims to be the tracker; no "
                "measurement is taken until it is gone",
            )
        return holders[0]

    def _disagreement(self, result: TrackerMeasurement, before: float | None) -> str | None:
        """Why ``result`` disagrees with the stream, waiting briefly for its last samples."""
        assert self._history is not None
        deadline = time.monotonic() + STREAM_CATCH_UP_S
        while True:
            stream = self._history.update()
            why = check_against_stream(result, stream, requested_after_t_s=before)
            last = result.t_last_s
            behind = not stream or (last is not None and stream[-1].t_s < last)
            if why is None or not behind or time.monotonic() > deadline:
                return why
            time.sleep(0.01)

    def _refused(self, verb: str, exc: CommandError) -> DeviceError:
        if verb == "measure" and exc.code in BEAM_CODES:
            return BeamBroken(self.name, exc.code, f"measure: {exc.reason}")
        return super()._refused(verb, exc)

    def record(self) -> SampleRecording:
        """Every sample from now on, lossless, until the recording is closed (a path)."""
        self._raise_if_gone()
        key = self.bus.keys.state(self.device)
        return SampleRecording(self.bus.queue(key, TrackerSample, RECORDING_CAPACITY))

    def wait_ok(self, timeout_s: float) -> TrackerSample:
        """The first ok sample taken from now on (after a beam break, the re-acquisition).

        Raises `BeamBroken` with the last sample's status and reason after ``timeout_s``.
        """
        self._raise_if_gone()
        assert self._state is not None
        start = time.monotonic()
        deadline = start + timeout_s
        last: TrackerSample | None = None
        try:
            sample = self._state.wait_after(start, timeout_s)
            while True:
                last = sample
                if sample.status == "ok":
                    return sample
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                sample = self._state.wait_newer(sample.seq, remaining)
        except DeadlineError:
            self._raise_if_gone()
        status = last.status if last is not None else "no_target"
        why = f"{last.status}: {last.reason or 'no reading'}" if last else "no sample arrived"
        raise BeamBroken(self.name, status, f"no ok sample within {timeout_s:g} s; last: {why}")

    def select_target(self, target: str, timeout_s: float = 5.0) -> None:
        """Track another reflector or SMR (the tracker re-acquires: `wait_ok`)."""
        reply = self._call("select_target", SelectTarget(target=target), timeout_s)
        assert isinstance(reply, Ack)

    def start(self, timeout_s: float = 5.0) -> None:
        """Continuous measurement on."""
        self._call("start", Empty(), timeout_s)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Continuous measurement off: samples say ``stopped`` until `start`."""
        self._call("stop", Empty(), timeout_s)

    def uncertainty_model(self, timeout_s: float = 5.0) -> TrackerModel:
        """The tracker's stated measurement model (`cell.uncertainty`), for U(P)."""
        reply = self._call("uncertainty", Empty(), timeout_s)
        assert isinstance(reply, TrackerUncertainty)
        return reply.uncertainty


class SampleRecording:
    """The tracker's samples since `Tracker.record`, in arrival order; a context manager.

    A payload that does not decode or is oversized is dropped by the bus's queue and
    counted in ``garbled``; a full queue (the reader fell behind) is counted in
    ``overflowed``. Neither ever passes silently.
    """

    def __init__(self, queue: Queue[TrackerSample]) -> None:
        self._queue = queue
        self._samples: list[TrackerSample] = []
        self.overflowed = 0

    @property
    def garbled(self) -> int:
        """Payloads the queue dropped as not a sample (undecodable or oversized)."""
        counts = self._queue.drops.counts()
        return counts.get(UNDECODABLE, 0) + counts.get(OVERSIZED, 0)

    def take(self) -> list[TrackerSample]:
        """Every sample recorded so far (the earlier ones again)."""
        while True:
            try:
                sample = self._queue.get_nowait()
            except QueueOverflowError as exc:
                self.overflowed += exc.dropped
                continue
            except BusClosedError:
                break
            if sample is None:
                break
            self._samples.append(sample)
        return list(self._samples)

    def close(self) -> None:
        self.take()
        self._queue.close()

    def __enter__(self) -> SampleRecording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._queue.close()
