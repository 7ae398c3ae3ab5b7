"""Stiction at joint reversals: the servo sticks until it has built the torque to turn back.

Bath sec. 9: in continuous motion "sudden error spikes ... on the order of several hundred
microns ... typically occur during reversals of one or more robot joints", and "as speed
increased, both the amplitude and the duration of the spike became larger" (fig. 31). That
is the ballbar's reversal spike (quadrant glitch) of a PI servo against friction: when an
axis's set-point reverses, the friction torque it was overcoming must change sign, and the
motor stays where it is until the servo's torque, proportional and integral, exceeds the
breakaway friction. The proportional part grows with the error ε = u − m as the set-point
moves away; the integral part with ε and the time spent stuck. The motor breaks away when

    |ε| · (1 + t / T_i) ≥ ε_b

and then catches up with the set-point with the release time constant τ. A faster feed
moves the set-point away faster (the axis's acceleration at its reversal grows with v²),
so the error at breakaway grows with the feed, as ε ≈ ½·α^(1/3)·(2·ε_b·T_i)^(2/3) while the
integral decides and towards ε_b once the proportional part does; the stuck time shrinks,
but not as fast as the feed grows, so the spike also lasts longer along the path.

Only a reversal sticks: a motion that goes on in the same direction after a stop keeps its
friction torque, so the thesis's same-direction 5 µm steps (5.1.1) are untouched. And only
a reversal after sliding: the friction's pre-sliding regime (Dahl; LuGre) is elastic, so a
turn back before the axis has slid ε_b since its last reversal (a dithering correction at
the reversal itself) does not break away again. The motor
is what sticks, so the encoders see it (the robot's reported pose shows the lag); the
arm-side dead band of `devices.sim.drive.Transmission` comes on top of it. ε_b of zero (the
default) turns an axis's stiction off.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Stiction"]

_STILL_RAD = 1e-12  # set-point steps below this per tick keep the last direction


class Stiction:
    """Per-axis stiction of the motors at reversals, stepped at the robot's tick."""

    def __init__(
        self,
        breakaway_rad: ArrayLike,
        integral_s: float,
        release_s: float,
        tick_s: float,
        setpoint: ArrayLike,
    ) -> None:
        self._breakaway = np.asarray(breakaway_rad, dtype=float)
        if self._breakaway.shape != (6,) or np.any(self._breakaway < 0.0):
            raise ValueError(
                f"stiction breakaway needs 6 values ≥ 0 rad, got {self._breakaway.tolist()}"
            )
        if not (integral_s > 0.0 and release_s > 0.0):
            raise ValueError("stiction integral_s and release_s must be positive")
        self.active = bool(self._breakaway.any())
        self._integral = float(integral_s)
        self._decay = math.exp(-tick_s / release_s)
        self._tick = float(tick_s)
        self._u = np.array(setpoint, dtype=float)
        self._direction = np.zeros(6)
        self._stuck = np.zeros(6, dtype=bool)
        self._hold = np.zeros(6)
        self._since = np.zeros(6)
        self._offset = np.zeros(6)  # motor minus its servo's free response after a release
        self._slid = np.zeros(6)  # travel since the axis last reversed
        self._motor = np.array(setpoint, dtype=float)

    @property
    def stuck(self) -> NDArray[np.bool_]:
        """Which axes are stuck now (simulation truth)."""
        return self._stuck.copy()

    def holding(self, tolerance_rad: float) -> bool:
        """Whether a stuck axis holds its motor farther than ``tolerance_rad`` from the
        set-point: a fine point is not reached while it does."""
        if not (self.active and self._stuck.any()):
            return False
        return bool(np.any(self._stuck & (np.abs(self._u - self._hold) > tolerance_rad)))

    def update(
        self, setpoint: NDArray[np.float64], free: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The motor angles this tick, given the set-point and the servo's free response."""
        if not self.active:
            return free
        step = setpoint - self._u
        self._u = setpoint.copy()
        moving = np.abs(step) > _STILL_RAD
        direction = np.where(moving, np.sign(step), self._direction)
        turned = moving & (direction * self._direction < 0.0)
        reversed_now = turned & (self._slid >= self._breakaway) & (self._breakaway > 0.0)
        self._slid = np.where(turned, 0.0, self._slid + np.abs(step) * ~self._stuck)
        self._direction = direction
        if reversed_now.any():
            self._stuck |= reversed_now
            self._hold = np.where(reversed_now, self._motor, self._hold)
            self._since = np.where(reversed_now, 0.0, self._since)
            self._offset = np.where(reversed_now, 0.0, self._offset)
        motor = free + self._offset
        if self._stuck.any():
            self._since = self._since + self._tick * self._stuck
            error = np.abs(setpoint - self._hold)
            torque = error * (1.0 + self._since / self._integral)
            release = self._stuck & (torque >= self._breakaway)
            if release.any():
                self._offset = np.where(release, self._hold - free, self._offset)
                self._stuck &= ~release
            motor = np.where(self._stuck, self._hold, free + self._offset)
        self._offset *= self._decay
        self._motor = motor
        return motor
