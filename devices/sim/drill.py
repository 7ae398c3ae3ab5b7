"""The drill frame with its plate and holes, and the self-feeding pneumatic drill.

Thesis 2.4, 6.2-6.3 and 8.3: a self-feeding pneumatic drill with a bushing, mounted by its
Capto in the robot chuck, drills 6 mm holes in 3 mm aluminium plates clamped in a frame that
has its own Capto (fig. 2.8). The frame's z axis points into the plate (the drilling
direction; the ball-probe cost of eq. 6.15 puts probe centres at z = -19.05 mm), and holes
are given in frame coordinates on the plate's top surface, z = 0.

**How drilling disturbs the tool.** The feed is modelled as a disturbance D(t) of the true
end-effector pose about the bushing tip, which the world applies to everything on the robot
(flange, c1/c2, chuck, drill): what a reflector on c2 sees is what fig. 8.4 and 8.5 show.
The robot's encoders do not see it, so the reported pose is unaffected. It is not modelled as
a process wrench through the robot's compliance, so that the figures do not depend on the
robot model's stiffness.

* Without pre-pressure (the bushing about 0.1 mm above the plate, fig. 8.4, feed for 5 s):
  the thrust and the spindle torque push the machine off, about 0.1-0.25 mm and 0.06°, with
  a slow wander and some spindle vibration on top. The bushing floats with the machine, so
  the hole is drilled where the disturbed tip is.
* With pre-pressure (the bushing pressed on the plate, fig. 8.5): the contact holds the tip,
  drift is small, but the robot's servos pushing against the plate chatter: a ±0.1-0.15 mm
  band at a few Hz and rotations within ±0.02°. The tip sticks on the plate, so only a small
  fraction (`tip_slip_fraction`) of the disturbance reaches the hole.

The bushing is spring-loaded over a short stroke (`foot_stroke_m`, `foot_stiffness_N_per_m`),
as drilling end effectors' pressure feet are; the pre-pressure sensor closes at
`pre_pressure_compression_m`. That is an assumption: the thesis could not measure its
pressing force, only that it stayed below the IRB4400's collision detection and made the
machine immovable by hand (8.3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from devices.sim.noise import ColouredNoise
from devices.sim.seeding import rng_for

__all__ = ["DrillFrame", "DrillParams", "DrilledHole", "Hole", "SimDrill"]


@dataclass(frozen=True)
class DrilledHole:
    """Where a hole was truly drilled, in the drill frame's coordinates.

    Positions are (x, y) on the plate's top surface, m: the tip at feed start (entry) and
    at the end of the feed (exit). ``hole_id`` is the nearest planned hole (None if none
    lies within its own diameter); the errors are in-plane distances from it. The robot's
    sim agent publishes it as `cell.protocol.DrilledHole`.
    """

    hole_id: str | None
    planned_xy_m: tuple[float, float] | None
    entry_xy_m: tuple[float, float]
    exit_xy_m: tuple[float, float]
    pre_pressure: bool
    t_start_s: float
    t_end_s: float
    through: bool = True  # False when the feed stopped short of the depth
    frame: str = ""  # the drill frame's id

    @property
    def entry_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.entry_xy_m, self.planned_xy_m)

    @property
    def exit_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.exit_xy_m, self.planned_xy_m)

    @property
    def position_error_m(self) -> float | None:
        """Error of the hole's centre: the mean of entry and exit against the plan."""
        if self.planned_xy_m is None:
            return None
        centre = (
            (self.entry_xy_m[0] + self.exit_xy_m[0]) / 2,
            (self.entry_xy_m[1] + self.exit_xy_m[1]) / 2,
        )
        return math.dist(centre, self.planned_xy_m)


@dataclass(frozen=True)
class Hole:
    """A planned hole, in frame coordinates on the plate's top surface (m)."""

    id: str
    x_m: float
    y_m: float
    diameter_m: float = 6e-3
    depth_m: float = 3e-3


class DrillFrame:
    """The drill frame: its Capto, the plate's frame relative to it, the planned holes."""

    def __init__(
        self,
        frame_id: str,
        T_world_capto: Pose,
        T_capto_frame: Pose,
        holes: Sequence[Hole],
        plate_thickness_m: float = 3e-3,
        plate_size_m: tuple[float, float] = (0.20, 0.12),
    ) -> None:
        ids = [h.id for h in holes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"drill frame {frame_id}: hole ids must be unique, got {ids}")
        self.id = frame_id
        self.T_world_capto = T_world_capto
        self.T_capto_frame = T_capto_frame
        self.T_world_frame = T_world_capto @ T_capto_frame
        self.holes = list(holes)
        self.plate_thickness_m = plate_thickness_m
        self.plate_size_m = plate_size_m
        self._frame_from_world = self.T_world_frame.inv().matrix

    def to_frame(self, p_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """A world point in frame coordinates (z > 0 is inside the plate)."""
        return self._frame_from_world[:3, :3] @ p_world + self._frame_from_world[:3, 3]

    def on_plate(self, xy: NDArray[np.float64] | tuple[float, float]) -> bool:
        """Whether frame point (x, y) lies over the plate."""
        return 0.0 <= xy[0] <= self.plate_size_m[0] and 0.0 <= xy[1] <= self.plate_size_m[1]

    def nearest_hole(self, xy: tuple[float, float]) -> Hole | None:
        """The planned hole nearest to ``xy`` if it lies within that hole's diameter."""
        best = min(self.holes, key=lambda h: math.dist(xy, (h.x_m, h.y_m)), default=None)
        if best is None or math.dist(xy, (best.x_m, best.y_m)) > best.diameter_m:
            return None
        return best


@dataclass(frozen=True)
class DrillParams:
    """The drill's feed, pressure foot and the disturbance it causes. SI units, 1σ."""

    feed_rate_mps: float = 0.6e-3  # fig. 8.4: feed through 3 mm during 19 < t < 24 s
    retract_rate_mps: float = 5e-3
    foot_stroke_m: float = 2e-3
    foot_stiffness_N_per_m: float = 1e5  # 100 N/mm
    pre_pressure_compression_m: float = 0.3e-3  # sensor closes at 30 N
    ramp_s: float = 0.3  # thrust builds and decays with this time constant
    # Without pre-pressure (fig. 8.4): mean push-off during the cut, drawn per hole.
    thrust_offset_m: tuple[float, float] = (0.12e-3, 0.18e-3)  # along -z, uniform range
    lateral_offset_m: tuple[float, float] = (0.04e-3, 0.09e-3)  # random direction
    torque_rotation_rad: tuple[float, float] = (math.radians(0.04), math.radians(0.055))  # z
    tilt_rotation_rad: float = math.radians(0.015)  # 1σ about x and y
    wander_m: float = 12e-6  # 1 Hz wander, 1σ per axis
    wander_rad: float = math.radians(0.004)
    spindle_vibration_m: float = 5e-6  # 1σ, at 18 Hz
    # With pre-pressure (fig. 8.5).
    pressed_drift_fraction: float = 0.12  # of the free push-off that gets past the contact
    pressed_rotation_fraction: float = 0.05  # the foot's friction takes the spindle torque
    chatter_m: tuple[float, float, float] = (16e-6, 16e-6, 26e-6)  # 1σ, at 4 Hz
    chatter_rad: float = math.radians(0.0015)
    tip_slip_fraction: float = 0.1  # of the disturbance that moves a pressed tip


class SimDrill:
    """The drill in the chuck: spindle, feed, depth sensor, pressure foot, disturbance.

    The world steps it with the PLC's applied outputs and the foot's compression, and reads
    `disturbance` (a 6-vector about the bushing tip: translation m and rotation vector rad,
    in bushing axes), `depth_reached` and `pre_pressure`.
    """

    def __init__(self, params: DrillParams | None = None, seed: int = 0) -> None:
        self.params = p = params if params is not None else DrillParams()
        self._rng = rng_for(seed, "drill", "holes")
        self._wander = ColouredNoise(1.0, 0.7, 6, rng_for(seed, "drill", "wander"))
        self._spindle_vibration = ColouredNoise(18.0, 0.1, 3, rng_for(seed, "drill", "spindle"))
        self._chatter = ColouredNoise(4.0, 0.15, 6, rng_for(seed, "drill", "chatter"))
        self._wander_scale = np.array([p.wander_m] * 3 + [p.wander_rad] * 3)
        self._chatter_scale = np.array([*p.chatter_m] + [p.chatter_rad] * 3)
        self._pressed_fraction = np.array(
            [p.pressed_drift_fraction] * 3 + [p.pressed_rotation_fraction] * 3
        )
        self._push = np.zeros(6)
        self.spindle_on = False
        self.feeding = False
        self.travel_m = 0.0
        self.depth_m = 3e-3
        self.compression_m = 0.0
        self._cut = 0.0  # 0..1: how much thrust the bit takes now
        self._disturbance = np.zeros(6)

    @property
    def pre_pressure(self) -> bool:
        """The pressure-foot sensor."""
        return self.compression_m >= self.params.pre_pressure_compression_m

    @property
    def depth_reached(self) -> bool:
        return self.travel_m >= self.depth_m

    @property
    def cutting(self) -> bool:
        return self.feeding and self.spindle_on and not self.depth_reached

    def foot_force_N(self, compression_m: float) -> float:
        """The pressure foot's force for a compression (m); beyond the stroke it is solid."""
        p = self.params
        return p.foot_stiffness_N_per_m * min(max(compression_m, 0.0), p.foot_stroke_m)

    def start_hole(self, depth_m: float) -> None:
        """A new hole: its depth, and this hole's push-off (drawn from the seed)."""
        p = self.params
        self.depth_m = depth_m
        direction = self._rng.uniform(0.0, 2.0 * math.pi)
        lateral = self._rng.uniform(*p.lateral_offset_m)
        self._push = np.array(
            [
                lateral * math.cos(direction),
                lateral * math.sin(direction),
                -self._rng.uniform(*p.thrust_offset_m),
                self._rng.normal(0.0, p.tilt_rotation_rad),
                self._rng.normal(0.0, p.tilt_rotation_rad),
                self._rng.choice([-1.0, 1.0]) * self._rng.uniform(*p.torque_rotation_rad),
            ]
        )

    def step(self, dt_s: float, *, spindle_on: bool, feed_on: bool, compression_m: float) -> None:
        """Advance ``dt_s``: feed or retract, build or decay the thrust, update D(t)."""
        p = self.params
        self.spindle_on, self.compression_m = spindle_on, compression_m
        was_feeding = self.feeding
        self.feeding = feed_on and spindle_on
        if self.feeding and not was_feeding and self.travel_m == 0.0:
            self.start_hole(self.depth_m)
        if self.feeding:
            self.travel_m = min(self.travel_m + p.feed_rate_mps * dt_s, self.depth_m + 1e-3)
        else:
            self.travel_m = max(self.travel_m - p.retract_rate_mps * dt_s, 0.0)
        target = 1.0 if self.cutting else 0.0
        self._cut += (target - self._cut) * (1.0 - math.exp(-dt_s / p.ramp_s))
        wander = self._wander.advance(dt_s) * self._wander_scale
        vibration = self._spindle_vibration.advance(dt_s) * p.spindle_vibration_m
        chatter = self._chatter.advance(dt_s) * self._chatter_scale
        pressed = self.pre_pressure
        push = self._push * self._pressed_fraction if pressed else self._push
        d = self._cut * (push + (0.0 if pressed else 1.0) * wander)
        d[:3] += (1.0 if self.spindle_on else 0.0) * vibration
        if pressed:
            d += chatter
        self._disturbance = d

    @property
    def disturbance(self) -> NDArray[np.float64]:
        """D(t) about the bushing tip, in bushing axes: (dx, dy, dz) m, (rx, ry, rz) rad."""
        return self._disturbance.copy()

    def tip_offset(self) -> NDArray[np.float64]:
        """How far the true tip moves with D: all of it when free, a slip when pressed."""
        d = self._disturbance[:3].copy()
        if self.pre_pressure:
            d *= self.params.tip_slip_fraction
        return d
