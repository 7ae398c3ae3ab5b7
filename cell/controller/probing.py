"""Probing inside a task: operator steps, the tracker's target, ball-prism (SMR) points.

The calibrations of thesis 6.2-6.4 and the verification of a final state need the operator
in the middle of a task: to put the 1.5-inch ball prism on a surface, to move the 6DOF
reflector from one Capto to another. Each step is an instruction the operator acknowledges
(journalled like a ``message``); in simulation the simulated operator then does it, with
the ball on the site the simulation computes from its truth. The tracker turns to the ball
or the reflector (``select_target``) and re-acquires it before anything is measured.

A set of ball points is one instruction ("probe the face of hexapod-1's Capto: 12 points"):
the operator holds the ball still at each point while the tracker takes its window, as a
tracker's stable-point mode does. The points are given in the body's own frame, on its
nominal surfaces (`BallPoint`).

The fits weigh every measurement by the part of the tracker's error that changes within a
session (`POINT_SIGMA_PPM`, `ROTATION_SIGMA_RAD`); what stays constant over a session is
common to nearby points and cancels in the relations measured here, except the distance
meter's offset, which the LTD800 draws anew at every acquisition (table 5.5: ADM ±25 µm at
2σ): two acquisitions in one relation add √2 · 12.5 µm (`ADM_SIGMA_M`) to its uncertainty.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cell.clients import BeamBroken, DeviceDeadline
from cell.controller.errors import AbortError, MeasurementError
from cell.controller.measure import Measurement, measure_point, measure_reflector
from cell.report import Residual

if TYPE_CHECKING:
    from cell.clients.sim import SimOperator
    from cell.controller.context import ControllerContext

__all__ = [
    "ADM_SIGMA_M",
    "POINT_SIGMA_PPM",
    "REFLECTOR",
    "ROTATION_SIGMA_RAD",
    "SMR",
    "BallPoint",
    "expanded",
    "instruct",
    "mount_reflector",
    "point_sigma_m",
    "probe_points",
    "reflector_on",
    "track",
    "window_sigmas",
]

REFLECTOR, SMR = "reflector", "smr"
"""The tracker's targets: the 6DOF reflector and the 1.5-inch ball prism."""

POINT_SIGMA_PPM = 2.0e-6
"""1σ per coordinate of a position's error that changes within a session, as a fraction of
the range: LTD800 ±10 ppm at 2σ (thesis table 5.5), of whose variance about a fifth moves
during a session (fig. 5.9: the 8 s spread is ±0.02-0.03 mm at 4 m)."""

ROTATION_SIGMA_RAD = 1.1e-4
"""1σ per axis of the 6DOF orientation's error that changes within a session (±0.02° 2σ,
table 5.5, of which about half moves within a session)."""

ADM_SIGMA_M = 12.5e-6
"""1σ of the LTD800's distance-meter offset, drawn anew at each acquisition (±25 µm 2σ)."""


def point_sigma_m(position_m: NDArray[np.float64] | Sequence[float]) -> float:
    """`POINT_SIGMA_PPM` at the range of ``position_m`` (the tracker is at the world origin)."""
    return POINT_SIGMA_PPM * max(float(np.linalg.norm(position_m)), 1.0)


def window_sigmas(
    position_m: NDArray[np.float64] | Sequence[float], lever_m: float
) -> tuple[list[float], list[float]]:
    """The 1σ parts one 6DOF window adds to a relation that reaches ``lever_m`` from the
    reflector: its position per axis, its turn per axis, and that turn moving the
    relation's far end across the lever (two axes)."""
    sigma = point_sigma_m(position_m)
    turn = ROTATION_SIGMA_RAD
    return [sigma] * 3 + [turn * lever_m] * 2, [turn] * 3


def expanded(position_sigmas_m: Sequence[float], rotation_sigmas_rad: Sequence[float]) -> Residual:
    """U (k = 2) of a relation from 1σ parts: 2·√(Σσ²) in position and in rotation.

    The parts are per axis and per independent source; for Gaussian errors the length of
    the error vector lies within U in about 99 % of cases (three axes).
    """
    return Residual(
        position_m=2.0 * math.sqrt(sum(s * s for s in position_sigmas_m)),
        rotation_rad=2.0 * math.sqrt(sum(s * s for s in rotation_sigmas_rad)),
    )


@dataclass(frozen=True)
class BallPoint:
    """Where the ball goes: ``feature`` of ``body`` at (u, v) in the body's frame (m, rad).

    ``body`` is a module or the drill frame (their Capto, and the frame's plate), or
    ``bushing``; see `devices.sim.smr` for the features and their coordinates.
    """

    body: str
    feature: str
    u: float = 0.0
    v: float = 0.0
    hole: str | None = None

    def describe(self) -> str:
        if self.hole is not None:
            return f"the edge of hole {self.hole}"
        return f"{self.feature} at ({self.u * 1e3:.1f}, {self.v * 1e3:.1f}) mm"


def instruct(
    ctx: ControllerContext,
    index: int,
    text: str,
    simulate: Callable[[SimOperator], None] | None = None,
) -> None:
    """Ask the operator, journal the answer, and in simulation have it done."""
    answer = ctx.operator.acknowledge(text)
    ctx.store.record_acknowledgement(
        ctx.run_id, index, text, by=answer.by, accepted=answer.accepted
    )
    if not answer.accepted:
        raise AbortError(answer.reason or "the operator did not acknowledge")
    sim = ctx.clients.sim
    if simulate is not None and sim is not None:
        simulate(sim)


def track(ctx: ControllerContext, index: int, target: str) -> None:
    """Turn the tracker to ``target`` and wait until it has re-acquired it."""
    tracker, settings = ctx.clients.tracker, ctx.settings
    if ctx.plant.tracking == target:
        return
    tracker.select_target(target, timeout_s=settings.device_timeout_s)
    ctx.plant.tracking = target
    try:
        tracker.wait_ok(settings.reacquire_timeout_s)
    except (BeamBroken, DeviceDeadline) as exc:
        raise MeasurementError(
            f"the tracker did not acquire the {target} within "
            f"{settings.reacquire_timeout_s:g} s ({exc.reason}): is it in the beam's view?",
            code="beam_broken",
        ) from exc
    ctx.note(f"the tracker follows the {target}", index)


def mount_reflector(ctx: ControllerContext, index: int, body: str, text: str) -> None:
    """The operator moves the reflector onto ``body`` (c1, c2, a module, the frame)."""
    timeout_s = ctx.settings.device_timeout_s
    instruct(
        ctx,
        index,
        text,
        lambda sim: sim.mount_reflector(REFLECTOR, body, timeout_s=timeout_s),
    )
    ctx.plant.reflector_on = body
    if ctx.plant.tracking == REFLECTOR:
        # The beam broke while it was carried; if it does not come back, the next
        # measurement says why.
        with contextlib.suppress(BeamBroken, DeviceDeadline):
            ctx.clients.tracker.wait_ok(ctx.settings.reacquire_timeout_s)


def reflector_on(
    ctx: ControllerContext, index: int, *, settle_s: float, window_s: float
) -> Measurement:
    """The reflector's pose where it is: the tracker on it, one window (6DOF)."""
    track(ctx, index, REFLECTOR)
    return measure_reflector(ctx, index, settle_s=settle_s, window_s=window_s)


def probe_points(
    ctx: ControllerContext,
    index: int,
    what: str,
    points: Sequence[BallPoint],
    *,
    settle_s: float,
    window_s: float,
) -> NDArray[np.float64]:
    """The ball's centre at each point (world, m), (N, 3), in order: one instruction.

    The tracker turns to the ball once it rests on the first point.
    """
    instruct(
        ctx,
        index,
        f"With the 1.5-inch ball prism, probe {what}: {len(points)} points; hold the ball "
        "still at each until the tracker has it",
    )
    sim = ctx.clients.sim
    timeout_s = ctx.settings.device_timeout_s
    centres = []
    for point in points:
        ctx.check()
        if sim is not None:
            sim.place_smr(
                point.body, point.feature, point.u, point.v, point.hole, timeout_s=timeout_s
            )
        track(ctx, index, SMR)
        centres.append(measure_point(ctx, index, settle_s=settle_s, window_s=window_s).position_m)
    if sim is not None:
        sim.place_smr(None, timeout_s=timeout_s)
    return np.array(centres)
