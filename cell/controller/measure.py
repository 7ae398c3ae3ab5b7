"""Tracker measurements the loop may trust: windowed means after settling, never stale data.

A measurement is the mean over a window of samples taken after the request (the tracker
agent guarantees that), started ``settle_s`` after the motion ended, with the proper mean
of rotations (thesis 3.2.5). A window that saw the beam break is thrown away whole: the
samples after a re-acquisition carry a new distance-meter offset, and a mean across the
break would mix two sessions. On a break the controller waits a bounded time for the
tracker to re-acquire (`Tracker.wait_ok`), settles again and measures again; if the beam
does not come back, the task fails with the tracker's reason. Nothing here ever returns an
old value as new.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cell.clients import BeamBroken, DeviceDeadline
from cell.controller.errors import MeasurementError
from cell.geometry import Pose

if TYPE_CHECKING:
    from cell.controller.context import ControllerContext
    from cell.protocol import TrackerMeasurement

MIN_SAMPLE_RATE_HZ = 10.0
"""A window must hold at least this many ok samples per second (the LTD800 gives 100)."""

MAX_BEAM_BREAKS = 3
"""Breaks tolerated within one measurement before the task gives up."""


@dataclass(frozen=True)
class Measurement:
    """The mean reflector pose over one window, with its spread."""

    T_world_reflector: Pose
    n: int
    std_position_m: float
    std_rotation_rad: float
    beam_breaks: int = 0
    paused_s: float = 0.0
    """Time spent waiting for the beam and settling again; the loop's clock leaves it out."""


def min_samples(window_s: float) -> int:
    return max(3, math.floor(window_s * MIN_SAMPLE_RATE_HZ))


@dataclass(frozen=True)
class PointMeasurement:
    """The mean position of the ball prism (SMR) over one window, with its spread."""

    position_m: NDArray[np.float64]
    n: int
    std_position_m: float
    beam_breaks: int = 0


def measure_reflector(
    context: ControllerContext, task_index: int, *, settle_s: float, window_s: float
) -> Measurement:
    """Settle, then the mean of one window of ok samples; waits out beam breaks (bounded)."""
    result, breaks, paused_s = _window(context, task_index, settle_s, window_s)
    return Measurement(
        result.pose(),
        result.n,
        result.std_position_m,
        result.std_rotation_rad,
        breaks,
        paused_s,
    )


def measure_point(
    context: ControllerContext, task_index: int, *, settle_s: float, window_s: float
) -> PointMeasurement:
    """The ball prism's centre: settle, then the mean of one window (3DOF), as above."""
    result, breaks, _ = _window(context, task_index, settle_s, window_s)
    if result.position_m is None:
        raise MeasurementError(
            f"the tracker measured {result.target!r} in {result.mode}, not the ball's position",
            code="measurement",
        )
    return PointMeasurement(
        np.array(result.position_m, dtype=float), result.n, result.std_position_m, breaks
    )


def _window(
    context: ControllerContext, task_index: int, settle_s: float, window_s: float
) -> tuple[TrackerMeasurement, int, float]:
    tracker, settings = context.clients.tracker, context.settings
    breaks, paused_s = 0, 0.0
    context.sleep(settle_s)
    _wait_while_acquiring(context, task_index)
    while True:
        context.check()
        try:
            result = tracker.measure(
                window_s=window_s,
                min_samples=min_samples(window_s),
                timeout_s=window_s + settings.device_timeout_s,
            )
            broken = None
            if result.n_rejected > 0:
                broken = (
                    f"{result.n_rejected} of {result.n + result.n_rejected} samples of the "
                    "window were not ok"
                )
        except BeamBroken as exc:
            context.fault(exc, task_index)
            broken = exc.reason
        if broken is None:
            return result, breaks, paused_s
        breaks += 1
        if breaks > MAX_BEAM_BREAKS:
            raise MeasurementError(
                f"the beam broke {breaks} times while measuring ({broken}); clear the line "
                "of sight from the tracker to the reflector",
                code="beam_broken",
            )
        started = context.clock.now()
        _wait_for_beam(context, task_index, broken)
        context.sleep(settle_s)
        paused_s += context.clock.now() - started


def _wait_while_acquiring(context: ControllerContext, task_index: int) -> None:
    """A tracker still locking onto a reflector just mounted is waited for, not a fault."""
    tracker = context.clients.tracker
    sample = tracker.latest()
    if sample is None or sample.status != "acquiring":
        return
    timeout_s = context.settings.reacquire_timeout_s
    context.note(
        f"the tracker is acquiring the reflector; waiting up to {timeout_s:g} s", task_index
    )
    try:
        tracker.wait_ok(timeout_s)
    except (BeamBroken, DeviceDeadline):
        return  # the window below fails with the tracker's reason, as a fault


def _wait_for_beam(context: ControllerContext, task_index: int, broken: str) -> None:
    timeout_s = context.settings.reacquire_timeout_s
    context.note(
        f"tracker beam broken ({broken}); waiting up to {timeout_s:g} s for it to "
        "re-acquire the reflector",
        task_index,
        level="warning",
    )
    start = context.clock.now()
    try:
        context.clients.tracker.wait_ok(timeout_s)
    except (BeamBroken, DeviceDeadline) as exc:
        raise MeasurementError(
            f"the tracker did not re-acquire the reflector within {timeout_s:g} s "
            f"({exc.reason}); clear the line of sight and lock the beam on the reflector",
            code="beam_broken",
        ) from exc
    context.note(
        f"beam re-acquired after {context.clock.now() - start:.1f} s; measuring again",
        task_index,
    )
