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
  steps by about −J_j·b_j·d_j, and a least-squares fit over the reversals gives b_j.

Pure: numpy on arrays, no clocks, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from cell.kinematics import SerialArm

__all__ = [
    "FeedForward",
    "Reversal",
    "ReversalModel",
    "identify",
    "point_jacobians",
    "reversals",
]

MIN_TRAVEL_RAD = 2e-4
"""An axis must travel this far one way before and after a turn for it to count as a
reversal (a wiggle smaller than the dead band reverses nothing)."""


class ReversalModel(BaseModel):
    """Each axis's lost motion at a reversal, and how far ahead the feed-forward looks."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    lost_motion_rad: tuple[float, float, float, float, float, float] = Field(
        description="b_j per axis 1-6, rad: what a reversal loses"
    )
    lookahead_m: float = Field(
        2e-4, ge=0.0, description="the direction ahead of the set-point: the servo's lag"
    )
    events: int = Field(0, ge=0, description="reversals the model was identified from")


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


def point_jacobians(
    arm: SerialArm, joints: ArrayLike, p_flange_point: ArrayLike
) -> NDArray[np.float64]:
    """(n, 3, 6): how the point at ``p_flange_point`` (flange frame) moves per axis, in base."""
    q = np.asarray(joints, dtype=float)
    p = np.asarray(p_flange_point, dtype=float)
    out = np.empty((len(q), 3, 6))
    for k, qk in enumerate(q):
        frames = arm.frames(qk)
        J = arm.jacobian_from_frames(frames)
        r = frames[6, :3, :3] @ p
        out[k] = J[:3] + np.cross(J[3:].T, r[None, :]).T  # v_point = v_flange + ω × r
    return out


class FeedForward:
    """The feed-forward offset of the tool point along one planned path (base frame)."""

    def __init__(
        self,
        model: ReversalModel,
        joints: ArrayLike,
        s_m: ArrayLike,
        jacobians: ArrayLike,
    ) -> None:
        q = np.asarray(joints, dtype=float)
        s = np.asarray(s_m, dtype=float)
        J = np.asarray(jacobians, dtype=float)
        if J.shape != (len(q), 3, 6):
            raise ValueError(f"jacobians must be (n, 3, 6) for n samples, got {J.shape}")
        self.model = model
        self.s_m = s
        self.events = reversals(q, s)
        b = np.asarray(model.lost_motion_rad, dtype=float)
        direction = np.zeros((len(s), 6))
        start = np.zeros(6)
        for axis in range(6):
            first = next((r for r in self.events if r.axis == axis), None)
            initial = -first.direction if first is not None else 0.0
            start[axis] = initial
            direction[:, axis] = initial
        for r in self.events:
            # the direction ahead of the set-point: it flips lookahead before the turn
            flip = r.s_m - model.lookahead_m
            direction[s >= flip, r.axis] = r.direction
        half = 0.5 * b * (direction - start[None, :])
        self.offsets = np.einsum("nij,nj->ni", J, half)

    def at(self, s_m: float) -> NDArray[np.float64]:
        """The offset at arc length ``s_m`` (step changes at the samples, no blending)."""
        i = int(np.searchsorted(self.s_m, s_m, side="right")) - 1
        return self.offsets[min(max(i, 0), len(self.offsets) - 1)]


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
    cumulative offset at each recorded cycle; ``joints``, ``joints_s_m`` and ``jacobians``
    the planned path as `FeedForward` takes it. Around each reversal isolated by
    ``isolation_m`` from any other, lines fitted to the correction ``before_m`` (from, to)
    before and ``after_m`` (from, to) after it are compared at the reversal; the step is
    about −J_j·b_j·d_j (the loop pays back what the arm lost). b_j is the least-squares fit
    over that axis's reversals, zero for an axis with none.
    """
    s = np.asarray(s_m, dtype=float)
    C = np.asarray(corrections_m, dtype=float)
    q = np.asarray(joints, dtype=float)
    qs = np.asarray(joints_s_m, dtype=float)
    J = np.asarray(jacobians, dtype=float)
    events = reversals(q, qs)
    numerator, denominator = np.zeros(6), np.zeros(6)
    used = 0
    for r in events:
        if any(o is not r and abs(o.s_m - r.s_m) < isolation_m for o in events):
            continue
        before = (s >= r.s_m - before_m[0]) & (s <= r.s_m - before_m[1])
        after = (s >= r.s_m + after_m[0]) & (s <= r.s_m + after_m[1])
        if before.sum() < 5 or after.sum() < 5:
            continue
        step = _line_at(s[after], C[after], r.s_m) - _line_at(s[before], C[before], r.s_m)
        k = min(int(np.searchsorted(qs, r.s_m)), len(qs) - 1)
        column = -J[k][:, r.axis] * r.direction
        numerator[r.axis] += float(column @ step)
        denominator[r.axis] += float(column @ column)
        used += 1
    b = np.where(denominator > 0.0, numerator / np.maximum(denominator, 1e-30), 0.0)
    b = np.maximum(b, 0.0)  # a dead band is not negative
    return ReversalModel(
        lost_motion_rad=tuple(float(v) for v in b),  # type: ignore[arg-type]
        lookahead_m=lookahead_m,
        events=used,
    )


def _line_at(x: NDArray[np.float64], y: NDArray[np.float64], at: float) -> NDArray[np.float64]:
    """The least-squares line through (x, y) (y is (n, 3)) evaluated at ``at``."""
    A = np.column_stack([np.ones_like(x), x - at])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return coef[0]
