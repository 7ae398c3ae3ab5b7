"""Joint reversals along a planned path: their prediction, a backlash model, its feed-forward.

The Bath seed ends with backlash as "the largest source of residual error" (sec. 9, 10):
feedback only reacts to an error it has measured, and automatic speed control halves the
spike at a cost in cycle time. A reversal, though, is known before it happens: the planned
path says where each axis turns back. So:

- `reversals` finds, from the axis angles sampled along the planned path (the nominal
  inverse kinematics, as the interpolator will command them), where each axis reverses;
- `ReversalModel` holds each axis's lost motion b_j at a reversal (rad): the arm trails its
  motor by b_j/2 in the direction it moves, so a reversal costs b_j (thesis 5.1.1, Bath 9);
- `FeedForward` turns the model into the offset of the tool point to command along the
  path, J_j·b_j/2·(d_j(s) − d_j(0)), with d_j the direction axis j will move ``lookahead_m``
  ahead: the set-point leads the arm through the dead band at the reversal instead of the
  loop finding the error afterwards. Relative to the start, so the loop keeps the steady
  state and the feed-forward only the changes;
- `identify` estimates b_j from the loop's own record of a feedback run without
  feed-forward: across each isolated reversal of axis j the loop's cumulative correction
  steps by about J_j·b_j·d_j (before it, the loop had paid back the arm's lag behind the
  old direction, after it the lag behind the new one), and a least-squares fit over the
  reversals gives b_j.

Pure: numpy on arrays, no clocks, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import lsq_linear

from cell.kinematics import SerialArm

__all__ = [
    "FeedForward",
    "Reversal",
    "ReversalModel",
    "combine",
    "flange_jacobians",
    "identify",
    "point_jacobians",
    "reversals",
]

MAX_LOST_MOTION_RAD = 1e-3
"""An identified dead band above this (0.06°, ten times a robot gearbox's) is taken as the
fit's failure to tell apart axes that reverse together, and bounded."""
LostMotion = Annotated[float, Field(ge=-0.1, le=0.1)]
"""An axis's lost motion, rad: a model beyond ±0.1 rad (5.7°) is garbage, not a gearbox."""
MIN_TRAVEL_RAD = 2e-4
"""An axis must travel this far one way before and after a turn for it to count as a
reversal (a wiggle smaller than the dead band reverses nothing)."""


class ReversalModel(BaseModel):
    """Each axis's lost motion at a reversal, and how far ahead the feed-forward looks."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    lost_motion_rad: tuple[
        LostMotion, LostMotion, LostMotion, LostMotion, LostMotion, LostMotion
    ] = Field(description="b_j per axis 1-6, rad: what a reversal loses")
    lookahead_m: float = Field(
        2e-4, ge=0.0, le=0.1, description="the direction ahead of the set-point: the servo's lag"
    )
    events: int = Field(0, ge=0, le=2**31, description="reversals the model was identified from")


@dataclass(frozen=True)
class Reversal:
    """Axis ``axis`` (0-5) turns back at arc length ``s_m`` and then moves ``direction``."""

    axis: int
    s_m: float
    direction: float


def reversals(
    joints: ArrayLike, s_m: ArrayLike, min_travel_rad: float = MIN_TRAVEL_RAD
) -> list[Reversal]:
    """The reversals of each axis along a path sampled at arc lengths ``s_m`` (ascending).

    A turn is where an axis's motion changes sign after it has moved at least
    ``min_travel_rad`` one way, and it is placed at the sample where the axis stood at its
    extreme. Sorted by arc length.
    """
    q = np.asarray(joints, dtype=float)
    s = np.asarray(s_m, dtype=float)
    if q.ndim != 2 or q.shape[1] != 6 or len(s) != len(q):
        raise ValueError(f"joints must be (n, 6) with n arc lengths, got {q.shape}, {s.shape}")
    found: list[Reversal] = []
    for axis in range(6):
        track = q[:, axis]
        direction = 0.0
        extreme_i = 0
        for i in range(1, len(track)):
            travel = track[i] - track[extreme_i]
            if direction == 0.0:
                if abs(travel) >= min_travel_rad:
                    direction = math.copysign(1.0, travel)
                    extreme_i = i
                continue
            if (track[i] - track[extreme_i]) * direction > 0.0:
                extreme_i = i  # still going the same way: a new extreme
            elif abs(track[i] - track[extreme_i]) >= min_travel_rad:
                found.append(Reversal(axis, float(s[extreme_i]), -direction))
                direction = -direction
                extreme_i = i
    return sorted(found, key=lambda r: r.s_m)


def flange_jacobians(arm: SerialArm, joints: ArrayLike) -> NDArray[np.float64]:
    """(n, 6, 6): the geometric Jacobian of the flange (linear; angular) in base, per sample."""
    q = np.asarray(joints, dtype=float)
    return np.stack([arm.jacobian_from_frames(arm.frames(qk)) for qk in q])


def point_jacobians(
    flange: ArrayLike, joints: ArrayLike, arm: SerialArm, p_flange_point: ArrayLike
) -> NDArray[np.float64]:
    """(n, 3, 6): how a point at ``p_flange_point`` (flange frame) moves per axis, in base."""
    J = np.asarray(flange, dtype=float)
    q = np.asarray(joints, dtype=float)
    p = np.asarray(p_flange_point, dtype=float)
    out = np.empty((len(J), 3, 6))
    for k in range(len(J)):
        r = arm.forward_matrix(q[k])[:3, :3] @ p
        out[k] = J[k][:3] + np.cross(J[k][3:].T, r[None, :]).T  # v_point = v_flange + ω × r
    return out


class FeedForward:
    """The feed-forward offset of the flange along one planned path, as the joints see it.

    Each axis's direction d_j starts as the plan's before its first reversal and flips at a
    reversal: once the *commanded* axis (the plan with the loop's corrections, without this
    feed-forward) has turned back by ``hysteresis_rad`` from its extreme, within
    ``window_m`` of a reversal the plan predicts. The commanded axis, not the plan alone,
    because the loop's correction moves where the axis truly turns (near a reversal the
    plan barely moves it); the plan's prediction, because only there may a turn count, so
    the loop's dither elsewhere never flips it. The offset is δq_j = b_j/2·(d_j − d_j(0)):
    at the flip the set-point jumps b_j ahead through the dead band instead of the arm
    losing it. It goes out as the flange twist J·δq (translation, rotation vector; base),
    which the interpolator's inverse kinematics turns back into δq: a translation alone
    would be spread over all six axes.
    """

    def __init__(
        self,
        model: ReversalModel,
        joints: ArrayLike,
        s_m: ArrayLike,
        jacobians: ArrayLike,
        window_m: float = 0.06,
        hysteresis_rad: float = 2e-5,
    ) -> None:
        q = np.asarray(joints, dtype=float)
        s = np.asarray(s_m, dtype=float)
        J = np.asarray(jacobians, dtype=float)
        if J.shape != (len(q), 6, 6):
            raise ValueError(f"jacobians must be the flange's (n, 6, 6), got {J.shape}")
        self.model = model
        self.s_m = s
        self.jacobians = J
        self.events = reversals(q, s)
        self.window_m = window_m
        self.hysteresis_rad = hysteresis_rad
        self._b = np.asarray(model.lost_motion_rad, dtype=float)
        self._start = np.zeros(6)
        for axis in range(6):
            first = next((r for r in self.events if r.axis == axis), None)
            self._start[axis] = -first.direction if first is not None else 0.0
        self.direction = self._start.copy()
        self._extreme: NDArray[np.float64] | None = None
        self.offset_rad = np.zeros(6)
        """δq of the last `update`, rad per axis."""

    def _near_reversal(self, s_m: float, axis: int, direction: float) -> bool:
        return any(
            r.axis == axis and r.direction == direction and abs(r.s_m - s_m) <= self.window_m
            for r in self.events
        )

    def update(
        self, s_m: float, commanded_rad: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """This cycle's flange translation (m) and rotation vector (rad) at arc length
        ``s_m``; ``commanded_rad`` is the axis set-point as commanded (with the correction
        and the last feed-forward)."""
        q = np.asarray(commanded_rad, dtype=float) - self.offset_rad
        if self._extreme is None:
            self._extreme = q.copy()
        d = self.direction
        ahead = (q - self._extreme) * d
        self._extreme = np.where(ahead > 0.0, q, self._extreme)  # further the same way
        back = (self._extreme - q) * d
        for axis in np.nonzero((back >= self.hysteresis_rad) & (self._b > 0.0))[0]:
            if self._near_reversal(s_m, int(axis), -d[axis]):
                d[axis] = -d[axis]
                self._extreme[axis] = q[axis]
        self.offset_rad = 0.5 * self._b * (d - self._start)
        i = min(max(int(np.searchsorted(self.s_m, s_m, side="right")) - 1, 0), len(self.s_m) - 1)
        twist = self.jacobians[i] @ self.offset_rad
        return twist[:3], twist[3:]


def identify(
    s_m: ArrayLike,
    corrections_m: ArrayLike,
    joints: ArrayLike,
    joints_s_m: ArrayLike,
    jacobians: ArrayLike,
    *,
    before_m: tuple[float, float] = (0.030, 0.003),
    after_m: tuple[float, float] = (0.025, 0.050),
    isolation_m: float = 0.06,
    lookahead_m: float = 2e-4,
) -> ReversalModel:
    """Each axis's lost motion from the loop's record of a feedback run without feed-forward.

    ``s_m`` (ascending) and ``corrections_m`` (n, 3) are the path's arc length and the loop's
    cumulative offset at each recorded cycle (feed-forward excluded); ``joints`` and
    ``joints_s_m`` the planned path, ``jacobians`` (n, 3, 6) how the loop's target (the SMR)
    moves per axis along it (`point_jacobians`). Reversals closer than ``isolation_m`` are
    one event; lines fitted to the correction ``before_m`` (from, to) before an event and
    ``after_m`` (from, to) after it are compared, and the step is about Σ J_j·b_j·d_j over
    the axes reversing there. The b_j ≥ 0 are the non-negative least-squares fit over all
    events, zero for an axis that never reverses, bounded by `MAX_LOST_MOTION_RAD`.
    """
    s = np.asarray(s_m, dtype=float)
    C = np.asarray(corrections_m, dtype=float)
    q = np.asarray(joints, dtype=float)
    qs = np.asarray(joints_s_m, dtype=float)
    J = np.asarray(jacobians, dtype=float)
    events = reversals(q, qs)
    groups: list[list[Reversal]] = []  # reversals too close to tell apart: one step
    for r in events:
        if groups and r.s_m - groups[-1][-1].s_m < isolation_m:
            groups[-1].append(r)
        else:
            groups.append([r])
    rows, steps = [], []
    for group in groups:
        first, last = group[0].s_m, group[-1].s_m
        before = (s >= first - before_m[0]) & (s <= first - before_m[1])
        after = (s >= last + after_m[0]) & (s <= last + after_m[1])
        if before.sum() < 5 or after.sum() < 5:
            continue
        step = _line_at(s[after], C[after], last) - _line_at(s[before], C[before], first)
        row = np.zeros((3, 6))
        for r in group:
            k = min(int(np.searchsorted(qs, r.s_m)), len(qs) - 1)
            row[:, r.axis] += J[k][:, r.axis] * r.direction
        rows.append(row)
        steps.append(step)
    if not rows:
        return ReversalModel(lost_motion_rad=(0.0,) * 6, lookahead_m=lookahead_m, events=0)
    A = np.concatenate(rows)
    y = np.concatenate(steps)
    seen = np.abs(A).sum(axis=0) > 0.0
    b = np.zeros(6)
    # Bounded least squares, 0 ≤ b ≤ MAX_LOST_MOTION_RAD: axes that only ever reverse
    # together are not told apart by the data, and would otherwise trade huge values.
    fit = lsq_linear(A[:, seen], y, bounds=(0.0, MAX_LOST_MOTION_RAD))
    b[seen] = fit.x
    return ReversalModel(
        lost_motion_rad=tuple(float(v) for v in b),
        lookahead_m=lookahead_m,
        events=len(rows),
    )


def combine(models: list[ReversalModel]) -> ReversalModel:
    """Models identified on several paths, weighted by their reversals."""
    weights = np.array([max(m.events, 0) for m in models], dtype=float)
    b = np.array([m.lost_motion_rad for m in models])
    mean = (weights[:, None] * b).sum(axis=0) / max(weights.sum(), 1.0)
    return ReversalModel(
        lost_motion_rad=tuple(float(v) for v in mean),
        lookahead_m=models[0].lookahead_m,
        events=int(weights.sum()),
    )


def _line_at(x: NDArray[np.float64], y: NDArray[np.float64], at: float) -> NDArray[np.float64]:
    """The least-squares line through (x, y) (y is (n, 3)) evaluated at ``at``."""
    A = np.column_stack([np.ones_like(x), x - at])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return coef[0]
