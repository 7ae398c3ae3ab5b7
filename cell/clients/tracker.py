"""The tracker proxy: the latest sample, windowed measurements, waiting out a beam break."""

from __future__ import annotations

import time
from types import TracebackType

from cell.bus import BusClosedError, CommandError, DeadlineError, Queue, QueueOverflowError
from cell.clients.base import DeviceClient
from cell.clients.errors import BeamBroken, DeviceError
from cell.protocol import (
    Ack,
    DecodeError,
    Empty,
    ErrorCode,
    SelectTarget,
    TrackerMeasure,
    TrackerMeasurement,
    TrackerSample,
)

__all__ = ["BEAM_CODES", "SampleRecording", "Tracker"]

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
        ``min_samples`` were ok, `DeviceRefused` when the deadline cut the window short.
        """
        request = TrackerMeasure(samples=samples, window_s=window_s, min_samples=min_samples)
        result = self._call("measure", request, timeout_s)
        assert isinstance(result, TrackerMeasurement)
        if result.status != "ok" or result.n == 0:
            raise BeamBroken(self.name, result.status, f"measure: no ok sample ({result.status})")
        return result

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


class SampleRecording:
    """The tracker's samples since `Tracker.record`, in arrival order; a context manager.

    A payload that does not decode is dropped and counted in ``garbled``; a full queue
    (the reader fell behind) is counted in ``overflowed``. Neither ever passes silently.
    """

    def __init__(self, queue: Queue[TrackerSample]) -> None:
        self._queue = queue
        self._samples: list[TrackerSample] = []
        self.garbled = 0
        self.overflowed = 0

    def take(self) -> list[TrackerSample]:
        """Every sample recorded so far (the earlier ones again)."""
        while True:
            try:
                sample = self._queue.get_nowait()
            except QueueOverflowError as exc:
                self.overflowed += exc.dropped
                continue
            except DecodeError:
                self.garbled += 1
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
