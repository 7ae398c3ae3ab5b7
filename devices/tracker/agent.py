"""The tracker agent: every sample on the state stream, windowed measurements on request.

Continuous measurement (thesis 7.2: emScon's asynchronous continuous mode) publishes every
sample as a `TrackerSample`: a 6DOF pose (LTD800, 100 Hz) or a 3DOF position (FARO ION,
up to 512 Hz), its status and its target. A sample without a reading says why (beam
broken, out of angle or range, re-acquiring, stopped): a break is a status, never old data.

``measure`` averages samples taken after the request only: ``samples`` of them, or those of
a ``window_s`` that starts when the request is handled, with the mean of rotations of
thesis 3.2.5 (`cell.protocol.TrackerMeasurement.from_samples`). It stops collecting early
enough to answer within the querier's deadline. Fewer ok samples than ``min_samples``
answer ``reply_err`` with the code of the last bad status (``beam_broken``,
``out_of_angle``, ...), ``stopped``, or ``measurement`` when the deadline cut the window
short.
"""

from __future__ import annotations

import threading
import time

from cell.bus import STREAM, Bus, CommandContext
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
from devices.agent import Agent, DriverError
from devices.poses import pose_model
from devices.tracker.driver import Reading, TrackerDriver

__all__ = ["REPLY_MARGIN_S", "TrackerAgent"]

REPLY_MARGIN_S = 0.05
"""A measurement is answered this long before the querier's deadline, for the reply's trip."""


class _Collector:
    """Samples of one target taken after a request, until a count or a window is full."""

    def __init__(self, start_s: float, request: TrackerMeasure) -> None:
        self.target: str | None = None  # the target of the first sample taken
        self.start_s = start_s
        self.count, self.window_s = request.samples, request.window_s
        self.samples: list[TrackerSample] = []
        self.done = threading.Event()

    def add(self, sample: TrackerSample) -> None:
        if self.done.is_set() or sample.t_s <= self.start_s:
            return
        if self.target is None:
            self.target = sample.target
        elif sample.target != self.target:
            return
        if self.window_s is not None and sample.t_s > self.start_s + self.window_s:
            self.done.set()
            return
        self.samples.append(sample)
        ok = sum(1 for s in self.samples if s.status == "ok")
        if self.count is not None and ok >= self.count:
            self.done.set()


class TrackerAgent(Agent):
    kind = "tracker"

    def __init__(self, bus: Bus, device: DeviceId, driver: TrackerDriver) -> None:
        super().__init__(bus, device)
        self.driver = driver
        self._seq = 0
        self._target = ""
        self._last: TrackerSample | None = None
        self._collectors: list[_Collector] = []
        self._collectors_lock = threading.Lock()

    def _open(self) -> None:
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self.serve("measure", self._measure)
        self.serve("select_target", self._select_target)
        self.serve("start", self._start)
        self.serve("stop", self._stop)
        self.serve("uncertainty", self._uncertainty)
        self.driver.open(self._on_reading, self.driver_event)

    def _close(self) -> None:
        self.driver.close()

    # -- the stream -------------------------------------------------------------------------
    def _on_reading(self, reading: Reading) -> None:
        sample = self._sample(reading)
        self._target = reading.target
        self._last = sample
        self._publisher.put(sample)
        with self._collectors_lock:
            for collector in self._collectors:
                collector.add(sample)

    def _sample(self, reading: Reading) -> TrackerSample:
        seq, self._seq = self._seq, self._seq + 1
        fields: dict[str, object] = {}
        mode = reading.mode or self.driver.mode
        if reading.status == "ok":
            if mode == "6dof" and reading.T_world_reflector is not None:
                fields["T_world_reflector"] = pose_model(reading.T_world_reflector)
            elif reading.position_m is not None:
                p = reading.position_m
                fields["position_m"] = (float(p[0]), float(p[1]), float(p[2]))
            fields["sigma_position_m"] = reading.sigma_position_m
            fields["sigma_rotation_rad"] = reading.sigma_rotation_rad
        return TrackerSample(
            seq=seq,
            t_s=reading.t_s,
            target=reading.target,
            mode=mode,
            status=reading.status,
            reason=reading.reason,
            **fields,
        )

    # -- commands ---------------------------------------------------------------------------
    def _measure(self, request: TrackerMeasure, context: CommandContext) -> TrackerMeasurement:
        start = time.monotonic()
        collector = _Collector(start, request)
        with self._collectors_lock:
            self._collectors.append(collector)
        period = 1.0 / self.driver.rate_hz
        if request.window_s is not None:
            wanted = request.window_s
        else:
            assert request.samples is not None  # a TrackerMeasure gives exactly one of them
            wanted = request.samples * period
        until = start + wanted + 3.0 * period  # the window's last sample is in by then
        if context.deadline is not None:
            until = min(until, context.deadline - REPLY_MARGIN_S)
        try:
            collector.done.wait(max(until - time.monotonic(), 0.0))
        finally:
            with self._collectors_lock:
                self._collectors.remove(collector)
        samples = list(collector.samples)
        good = sum(1 for s in samples if s.status == "ok")
        if good < request.min_samples:
            raise DriverError(*self._shortfall(samples, good, request, collector.done.is_set()))
        return TrackerMeasurement.from_samples(samples)

    def _shortfall(
        self, samples: list[TrackerSample], good: int, request: TrackerMeasure, complete: bool
    ) -> tuple[str, str]:
        asked = f"{request.samples} samples" if request.samples else f"{request.window_s:g} s"
        got = f"{good} of {len(samples)} samples ok over {asked} ({request.min_samples} needed)"
        bad = [s for s in samples if s.status != "ok"]
        last = self._last
        if not bad and last is not None and last.status != "ok":
            bad = [last]  # e.g. a stopped tracker, which says so only ten times a second
        if bad:
            last = bad[-1]
            return last.status, f"{got}; {last.status}: {last.reason or 'no reading'}"
        if not samples:
            return ErrorCode.MEASUREMENT, f"no sample of {self._target!r} arrived ({asked})"
        why = "the deadline cut the measurement short" if not complete else "too few samples"
        return ErrorCode.MEASUREMENT, f"{got}: {why}"

    def _select_target(self, request: SelectTarget, context: CommandContext) -> Ack:
        self.driver.select_target(request.target)
        return Ack(detail=f"tracking {request.target}")

    def _start(self, request: Empty, context: CommandContext) -> Ack:
        self.driver.start()
        return Ack(detail="measuring")

    def _stop(self, request: Empty, context: CommandContext) -> Ack:
        self.driver.stop()
        return Ack(detail="stopped")

    def _uncertainty(self, request: Empty, context: CommandContext) -> TrackerUncertainty:
        return TrackerUncertainty(uncertainty=self.driver.uncertainty())
