"""The simulated laser tracker: Leica LTD800 (6DOF) and FARO ION (3DOF) measurement models.

Sources: thesis 2.1 and 5.2 (table 5.5, figs. 5.9-5.10) for the LTD800, Bath paper sec. 2
for the FARO ION. World is the tracker frame (docs/conventions.md), so the tracker head
sits at the world origin; its horizontal range is measured from world +x, its vertical
range from the world xy-plane.

Error model, per coordinate, in the beam frame (radial along the beam, two lateral):

* **Bias**, constant over a session: the lateral part is a smooth function of the beam
  direction (angle-encoder eccentricity and axis errors: a constant plus first/second
  harmonics in azimuth and a harmonic in elevation, so calibration cannot absorb it as one
  rigid offset); the radial part is the absolute distance meter's offset, drawn again at
  every re-acquisition because the ADM re-initialises the distance (table 5.5: ADM ±25 µm
  2σ caps it for the LTD800).
* **Floor vibration**, a second-order low-pass process with its corner at 0.4 Hz (fig. 5.10:
  most of the variance lies below 1 Hz), sized so that the 8 s spread at 4 m matches fig. 5.9
  (position within about ±0.02-0.03 mm of the mean, angles within about ±0.02°).
* **White noise**, small (the readout).
* **Dynamic error** for moving targets, white, sized so that the total 2σ grows from the static
  to the slow and fast specifications (±10/20/40 ppm for the LTD800).

For the LTD800 a static coordinate has σ = 4.75 ppm of the range (19 µm at 4 m, so that
2σ stays inside ±10 ppm, thesis 5.2), split in variance 81.5 % bias, 16 % vibration and
2.5 % white: only σ ≈ 8 µm of it moves during a measurement, so repeatability is much better
than absolute accuracy. Orientation (6DOF only) has the same structure in the reflector frame
with σ = 0.0095° (±0.02° 2σ, table 5.5), split 55 / 42 / 3 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose
from cell.se3 import matrix_from_rotvec
from cell.uncertainty import TrackerModel
from devices.sim.noise import ColouredNoise
from devices.sim.seeding import rng_for

__all__ = [
    "ION",
    "LTD800",
    "SimTracker",
    "SpeedClass",
    "TrackerReading",
    "TrackerSpec",
    "TrackerStatus",
    "tracker_spec",
    "uncertainty_model",
]


class TrackerStatus(StrEnum):
    """Why a sample does or does not carry a measurement."""

    OK = "ok"
    NO_TARGET = "no_target"  # no reflector is mounted anywhere
    BEAM_BROKEN = "beam_broken"  # line of sight lost, beam interrupted, or target too fast
    OUT_OF_ANGLE = "out_of_angle"  # the reflector faces too far away from the tracker
    OUT_OF_RANGE = "out_of_range"  # beyond distance, horizontal or vertical range
    ACQUIRING = "acquiring"  # the beam is back on the target; the tracker is re-locking


class SpeedClass(StrEnum):
    """The accuracy class of table 5.5 that a target speed falls in."""

    STATIC = "static"
    SLOW = "slow"
    FAST = "fast"


@dataclass(frozen=True)
class TrackerSpec:
    """What a tracker model can measure, and how well. Lengths in m, angles in rad, 1σ.

    A coordinate's static σ is ``a + b·R`` at range R for the radial and lateral beam axes.
    ``position_split`` and ``orientation_split`` divide the variance between the session
    bias, the floor vibration and the white noise; each sums to 1.
    """

    model: str
    dof: int
    sample_rate_hz: float
    distance_range_m: tuple[float, float]
    azimuth_limit_rad: float  # ± about world +x
    elevation_range_rad: tuple[float, float]  # from the world xy-plane
    acceptance_half_angle_rad: float  # reflector axis vs the beam
    radial_sigma: tuple[float, float]  # (a [m], b [m/m]) of σ = a + b·R
    lateral_sigma: tuple[float, float]
    adm_bias_cap_m: float  # the ADM offset drawn at each acquisition is at most this σ
    orientation_sigma_rad: float = 0.0
    orientation_range_m: tuple[float, float] = (0.0, math.inf)
    position_split: tuple[float, float, float] = (0.815, 0.16, 0.025)  # bias, vibration, white
    orientation_split: tuple[float, float, float] = (0.55, 0.42, 0.03)
    vibration_corner_hz: float = 0.4
    vibration_damping: float = 0.4
    static_max_speed_mps: float = 0.001  # at or below: the static accuracy class
    slow_max_speed_mps: float = 0.010  # at or below: slow; above: fast
    slow_sigma_factor: float = 2.0  # total σ relative to static (±20 vs ±10 ppm)
    fast_sigma_factor: float = 4.0  # (±40 vs ±10 ppm)
    max_radial_speed_mps: float = 6.0  # table 5.5: > 6.0 m/s along the beam
    max_lateral_speed_mps: float = 4.0  # table 5.5: > 4.0 m/s across the beam
    reacquire_s: float = 2.5
    acquire_max_speed_mps: float = 0.010  # the ADM needs a steady target to re-lock
    latency_s: float = 0.0  # from a sample's instant to its delivery to the controller
    stamp_jitter_s: float = 0.0  # 1σ of a sample's time stamp on the controller's clock

    def __post_init__(self) -> None:
        if self.dof not in (3, 6):
            raise ValueError(f"tracker {self.model}: dof must be 3 or 6, got {self.dof}")
        if not self.sample_rate_hz > 0.0:
            raise ValueError(f"tracker {self.model}: sample_rate_hz must be positive")
        for name in ("position_split", "orientation_split"):
            split = getattr(self, name)
            if len(split) != 3 or min(split) < 0.0 or abs(sum(split) - 1.0) > 1e-9:
                raise ValueError(
                    f"tracker {self.model}: {name} (bias, vibration, white) must be three "
                    f"fractions ≥ 0 that sum to 1, got {split}"
                )

    def sigma_m(self, distance_m: float) -> tuple[float, float]:
        """Static 1σ of a radial and of a lateral coordinate at ``distance_m``."""
        a_r, b_r = self.radial_sigma
        a_l, b_l = self.lateral_sigma
        return a_r + b_r * distance_m, a_l + b_l * distance_m

    def speed_class(self, speed_mps: float) -> SpeedClass:
        if speed_mps <= self.static_max_speed_mps:
            return SpeedClass.STATIC
        if speed_mps <= self.slow_max_speed_mps:
            return SpeedClass.SLOW
        return SpeedClass.FAST


LTD800 = TrackerSpec(
    model="LTD800",
    dof=6,
    sample_rate_hz=100.0,  # table 5.5: 6DOF measurement 100 Hz
    distance_range_m=(0.0, 40.0),  # table 5.5
    azimuth_limit_rad=math.radians(117.5),  # 235° horizontal
    elevation_range_rad=(math.radians(-22.5), math.radians(22.5)),  # 45° vertical
    acceptance_half_angle_rad=math.radians(40.0),  # thesis 2.1.2
    radial_sigma=(0.0, 4.75e-6),  # ±10 ppm 2σ for a static coordinate, 95 % of it used
    lateral_sigma=(0.0, 4.75e-6),
    adm_bias_cap_m=12.5e-6,  # ADM ±25 µm 2σ
    orientation_sigma_rad=math.radians(0.0095),  # ±0.02° 2σ, 95 % of it used
    orientation_range_m=(1.5, 15.0),
    reacquire_s=2.5,  # assumption: search, ADM distance and T-cam lock
    latency_s=0.005,  # assumption: emScon's event for a 100 Hz 6DOF sample
    stamp_jitter_s=0.0002,  # assumption: independent clocks (Bath 5.2)
)
"""Leica LTD800 with T-cam and the 6DOF reflector, table 5.5."""

ION = TrackerSpec(
    model="ION",
    dof=3,
    sample_rate_hz=512.0,  # Bath sec. 2: set to 512 Hz (up to ~860 Hz)
    distance_range_m=(0.0, 35.0),  # assumption: FARO ION working range
    azimuth_limit_rad=math.radians(135.0),  # assumption: 270° horizontal
    elevation_range_rad=(math.radians(-50.0), math.radians(75.0)),  # assumption
    acceptance_half_angle_rad=math.radians(30.0),  # assumption: 1.5" SMR acceptance
    radial_sigma=(5e-6, 0.25e-6),  # Bath sec. 2: MPE 10 µm + 0.5 µm/m, MPE taken as 2σ
    lateral_sigma=(7.5e-6, 3e-6),  # assumption: MPE 15 µm + 6 µm/m, typical of ADM trackers
    adm_bias_cap_m=math.inf,
    position_split=(0.5, 0.3, 0.2),  # an ADM read at 512 Hz is noisier than an interferometer
    # Moving targets (assumption): table 5.5's ×2 and ×4 are the LTD800's and include its
    # timing, which the simulation models apart (latency_s, stamp_jitter_s); at ×4 a sample
    # at 16.7 mm/s would carry 60 µm of noise at 2.5 m, and the seed's loop could not have
    # held its ballbar within 20 µm RMS at that feed (Bath sec. 6.3).
    slow_sigma_factor=1.25,
    fast_sigma_factor=1.5,
    reacquire_s=1.0,  # assumption: ADM re-acquisition of a steady SMR
    latency_s=0.002,  # assumption: the SDK delivers a 512 Hz sample within about a period
    stamp_jitter_s=0.0002,  # assumption: independent clocks (Bath 5.2)
)
"""FARO ION, ADM only, with a spherically mounted reflector (position only)."""

_PRESETS = {"LTD800": LTD800, "ION": ION}


def tracker_spec(model: str) -> TrackerSpec:
    """The preset for a tracker model named in the cell description (``LTD800``, ``ION``,
    or the optical CMM ``C-track`` of `devices.sim.cmm`)."""
    from devices.sim.cmm import CTRACK

    presets = {**_PRESETS, CTRACK.model: CTRACK}
    try:
        return presets[model]
    except KeyError:
        known = ", ".join(sorted(presets))
        raise ValueError(f"unknown tracker model {model!r}; known models: {known}") from None


@dataclass(frozen=True)
class TrackerReading:
    """One tracker sample. ``pose``/``position_m`` are set only when ``status`` is ``ok``.

    ``pose`` is T_world_reflector for a 6DOF tracker; a 3DOF tracker gives only
    ``position_m`` (the SMR centre in world). ``target`` names the body carrying the
    reflector; ``reason`` says in words why a sample carries no measurement.
    """

    status: TrackerStatus
    t_s: float
    target: str = ""
    pose: Pose | None = None
    position_m: NDArray[np.float64] | None = field(default=None, repr=False)
    speed_class: SpeedClass | None = None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.status is TrackerStatus.OK


def _direction_field(rng: np.random.Generator) -> NDArray[np.float64]:
    """Coefficients of a unit-variance smooth function of the beam direction.

    g(az, el) = c0 + c1·sin(az + φ1) + c2·sin(2·az + φ2) + c3·sin(3·el + φ3), with each
    c_k ~ N(0, 0.4): var = 0.4 + 3 × 0.4/2 = 1 over sessions.
    """
    return np.concatenate([rng.normal(0.0, math.sqrt(0.4), 4), rng.uniform(0, 2 * math.pi, 3)])


def _eval_field(coeffs: NDArray[np.float64], azimuth: float, elevation: float) -> float:
    c0, c1, c2, c3, p1, p2, p3 = coeffs
    return float(
        c0
        + c1 * math.sin(azimuth + p1)
        + c2 * math.sin(2.0 * azimuth + p2)
        + c3 * math.sin(3.0 * elevation + p3)
    )


class SimTracker:
    """A laser tracker locked on one reflector, sampled in simulated time.

    The caller (the simulated world) gives it the true reflector pose in world at each
    sample time and says whether the line of sight is clear; the tracker applies its range,
    angle and speed limits, loses and re-acquires the beam, and adds its errors. A sample
    without a measurement says why; a stale value is never returned as fresh.

    Samples must come in time order, at most at the tracker's sample rate. The tracker
    starts locked (the operator locked the beam on at the start of the session); after a
    break it re-acquires ``spec.reacquire_s`` after the target is back in view and steady.
    """

    def __init__(
        self,
        spec: TrackerSpec = LTD800,
        seed: int = 0,
        *,
        noise_seed: int | None = None,
        bias_scale: float = 1.0,
        noise_scale: float = 1.0,
    ) -> None:
        """``seed`` draws the session (bias, ADM); ``noise_seed`` (default ``seed``) the
        random noise, so that repeated runs of one session differ only by their noise.
        ``bias_scale`` scales the session bias (the direction field, the distance meter's
        offset, the orientation bias) and ``noise_scale`` the rest (vibration, white,
        dynamic): 1 is the specification, 0 removes them (`[sim.errors]`, for experiments)."""
        if min(bias_scale, noise_scale) < 0.0:
            raise ValueError(
                f"bias_scale and noise_scale must be ≥ 0, got {bias_scale}, {noise_scale}"
            )
        self._noise_scale = noise_scale
        self.spec = spec
        white_seed = seed if noise_seed is None else noise_seed
        self._rng_white = rng_for(white_seed, "tracker", "white")
        self._rng_adm = rng_for(seed, "tracker", "adm")
        bias = rng_for(seed, "tracker", "bias")
        self._field_horizontal = _direction_field(bias)
        self._field_vertical = _direction_field(bias)
        self._orientation_bias = bias.standard_normal(3)
        self._adm_bias = float(self._rng_adm.standard_normal())
        self._vibration = ColouredNoise(
            spec.vibration_corner_hz,
            spec.vibration_damping,
            6,
            rng_for(seed, "tracker", "vibration"),
        )
        scales = np.array([bias_scale, noise_scale, noise_scale])
        self._position_weights = np.sqrt(spec.position_split) * scales  # bias, vibration, white
        self._orientation_weights = np.sqrt(spec.orientation_split) * scales
        self._factors = {
            SpeedClass.STATIC: 1.0,
            SpeedClass.SLOW: spec.slow_sigma_factor,
            SpeedClass.FAST: spec.fast_sigma_factor,
        }
        self._min_period_s = 1.0 / spec.sample_rate_hz
        self._t_last: float | None = None
        self._p_last: NDArray[np.float64] | None = None
        self._locked = True
        self._acquiring_since: float | None = None
        self._blocked_until = -math.inf
        self._break_pending = False

    # -- faults ---------------------------------------------------------------------------
    def break_beam(self, duration_s: float = 0.0) -> None:
        """Interrupt the beam now (someone walks through it) for ``duration_s`` seconds.

        The lock is lost: the next sample says ``beam_broken``, and the tracker re-acquires
        once the beam is clear again.
        """
        if duration_s < 0.0:
            raise ValueError(f"duration_s must be ≥ 0, got {duration_s}")
        self._break_pending = True
        start = self._t_last if self._t_last is not None else -math.inf
        self._blocked_until = max(self._blocked_until, start + duration_s)

    @property
    def locked(self) -> bool:
        """True while the beam is locked on the reflector."""
        return self._locked

    # -- sampling -------------------------------------------------------------------------
    def sample(
        self,
        t_s: float,
        T_world_reflector: Pose | None,
        velocity_mps: ArrayLike | None = None,
        *,
        target: str = "",
        line_of_sight: bool = True,
        smr: bool = False,
    ) -> TrackerReading:
        """Measure the reflector at simulated time ``t_s``.

        ``T_world_reflector`` is the true pose (None when no reflector is mounted);
        ``velocity_mps`` its true velocity in world, or None to take it from the previous
        sample; ``line_of_sight`` False when an occluder cuts the beam. ``smr`` measures a
        ball prism instead: its centre is the pose's position, the reading is a position
        only (3DOF) with the same position errors, and neither its orientation nor the 6DOF
        range limits apply (the operator turns the ball towards the tracker).
        """
        spec = self.spec
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        dt = 0.0
        if self._t_last is not None:
            dt = t_s - self._t_last
            if dt < self._min_period_s * (1.0 - 1e-6):
                raise ValueError(
                    f"{spec.model} samples at {spec.sample_rate_hz:g} Hz: t_s={t_s:.6f} s is "
                    f"{dt * 1e3:.3f} ms after the previous sample, expected at least "
                    f"{self._min_period_s * 1e3:.3f} ms"
                )
        vibration = self._vibration.advance(dt)
        p_true = None if T_world_reflector is None else T_world_reflector.position
        velocity = self._velocity(t_s, dt, p_true, velocity_mps)
        self._t_last, self._p_last = t_s, None if p_true is None else p_true.copy()

        if T_world_reflector is None or p_true is None:
            return self._lost(TrackerStatus.NO_TARGET, t_s, target, "no reflector is mounted")
        distance = float(np.linalg.norm(p_true))
        problem = self._geometry_problem(T_world_reflector, distance, smr)
        if problem is not None:
            return self._lost(problem[0], t_s, target, problem[1])
        problem_text = self._beam_problem(t_s, line_of_sight, p_true, distance, velocity)
        if problem_text is not None:
            return self._lost(TrackerStatus.BEAM_BROKEN, t_s, target, problem_text)
        speed = float(np.linalg.norm(velocity))
        if not self._locked:
            if self._acquiring_since is None or speed > spec.acquire_max_speed_mps:
                self._acquiring_since = t_s
            waited = t_s - self._acquiring_since
            if waited < spec.reacquire_s:
                why = (
                    f"target moving at {speed * 1e3:.1f} mm/s; the ADM needs it below "
                    f"{spec.acquire_max_speed_mps * 1e3:.0f} mm/s to re-lock"
                    if speed > spec.acquire_max_speed_mps
                    else f"re-acquiring, {waited:.2f} of {spec.reacquire_s:.2f} s"
                )
                return TrackerReading(TrackerStatus.ACQUIRING, t_s, target, reason=why)
            self._locked, self._acquiring_since = True, None
            self._adm_bias = float(self._rng_adm.standard_normal())  # the ADM re-initialises
        return self._measure(
            t_s, target, T_world_reflector, p_true, distance, speed, vibration, smr
        )

    def _velocity(
        self,
        t_s: float,
        dt: float,
        p_true: NDArray[np.float64] | None,
        velocity_mps: ArrayLike | None,
    ) -> NDArray[np.float64]:
        if velocity_mps is not None:
            velocity = np.asarray(velocity_mps, dtype=float)
            if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
                raise ValueError(f"velocity_mps must be a finite 3-vector, got {velocity_mps!r}")
            return velocity
        if p_true is None or self._p_last is None or dt <= 0.0:
            return np.zeros(3)
        return (p_true - self._p_last) / dt

    def _geometry_problem(
        self, T_world_reflector: Pose, distance: float, smr: bool = False
    ) -> tuple[TrackerStatus, str] | None:
        spec = self.spec
        p = T_world_reflector.position
        d_min, d_max = spec.distance_range_m
        if not d_min < distance <= d_max:
            return TrackerStatus.OUT_OF_RANGE, (
                f"reflector at {distance:.3f} m; {spec.model} measures {d_min:g}-{d_max:g} m"
            )
        azimuth = math.atan2(p[1], p[0])
        if abs(azimuth) > spec.azimuth_limit_rad:
            return TrackerStatus.OUT_OF_RANGE, (
                f"reflector at {math.degrees(azimuth):.1f}° horizontal; {spec.model} covers "
                f"±{math.degrees(spec.azimuth_limit_rad):.1f}°"
            )
        elevation = math.atan2(p[2], math.hypot(p[0], p[1]))
        e_min, e_max = spec.elevation_range_rad
        if not e_min <= elevation <= e_max:
            return TrackerStatus.OUT_OF_RANGE, (
                f"reflector at {math.degrees(elevation):.1f}° vertical; {spec.model} covers "
                f"{math.degrees(e_min):.1f}° to {math.degrees(e_max):.1f}°"
            )
        if smr:
            return None
        if spec.dof == 6:
            o_min, o_max = spec.orientation_range_m
            if not o_min <= distance <= o_max:
                return TrackerStatus.OUT_OF_RANGE, (
                    f"6DOF reflector at {distance:.3f} m; orientation is measured only "
                    f"{o_min:g}-{o_max:g} m from the tracker"
                )
        # The reflector's z axis is its optical axis; it must point back along the beam.
        facing = float(-(T_world_reflector.rotation_matrix[:, 2] @ p) / distance)
        angle = math.acos(max(-1.0, min(1.0, facing)))
        if angle > spec.acceptance_half_angle_rad:
            return TrackerStatus.OUT_OF_ANGLE, (
                f"reflector turned {math.degrees(angle):.1f}° from the beam; usable within "
                f"±{math.degrees(spec.acceptance_half_angle_rad):.0f}°"
            )
        return None

    def _beam_problem(
        self,
        t_s: float,
        line_of_sight: bool,
        p_true: NDArray[np.float64],
        distance: float,
        velocity: NDArray[np.float64],
    ) -> str | None:
        spec = self.spec
        if self._break_pending or t_s < self._blocked_until:
            self._break_pending = False
            return "beam interrupted"
        if not line_of_sight:
            return "line of sight to the reflector is blocked"
        u = p_true / distance
        radial = float(velocity @ u)
        lateral = float(np.linalg.norm(velocity - radial * u))
        if abs(radial) > spec.max_radial_speed_mps or lateral > spec.max_lateral_speed_mps:
            return (
                f"target too fast to track: {abs(radial):.2f} m/s along and {lateral:.2f} m/s "
                f"across the beam (limits {spec.max_radial_speed_mps:g} and "
                f"{spec.max_lateral_speed_mps:g} m/s)"
            )
        return None

    def _lost(self, status: TrackerStatus, t_s: float, target: str, reason: str) -> TrackerReading:
        self._locked, self._acquiring_since = False, None
        return TrackerReading(status, t_s, target, reason=reason)

    def _measure(
        self,
        t_s: float,
        target: str,
        T_world_reflector: Pose,
        p_true: NDArray[np.float64],
        distance: float,
        speed: float,
        vibration: NDArray[np.float64],
        smr: bool = False,
    ) -> TrackerReading:
        spec = self.spec
        speed_class = spec.speed_class(speed)
        factor = self._factors[speed_class]
        w_bias, w_vibration, w_white = self._position_weights
        dynamic = self._noise_scale**2 * (factor * factor - 1.0)
        w_random = math.sqrt(w_white * w_white + dynamic)  # white + dynamic
        white = self._rng_white.standard_normal(6)

        sigma_radial, sigma_lateral = spec.sigma_m(distance)
        x, y, z = p_true
        azimuth = math.atan2(y, x)
        elevation = math.asin(z / distance)
        radial_bias = self._adm_bias * min(spec.adm_bias_cap_m, w_bias * sigma_radial)
        lateral_bias = w_bias * sigma_lateral
        error_radial = radial_bias + sigma_radial * (
            w_vibration * vibration[0] + w_random * white[0]
        )
        error_horizontal = lateral_bias * _eval_field(
            self._field_horizontal, azimuth, elevation
        ) + sigma_lateral * (w_vibration * vibration[1] + w_random * white[1])
        error_vertical = lateral_bias * _eval_field(
            self._field_vertical, azimuth, elevation
        ) + sigma_lateral * (w_vibration * vibration[2] + w_random * white[2])
        sa, ca = math.sin(azimuth), math.cos(azimuth)
        se, ce = math.sin(elevation), math.cos(elevation)
        # beam axes in world: radial (ce·ca, ce·sa, se), horizontal (−sa, ca, 0),
        # vertical (−se·ca, −se·sa, ce)
        position = np.array(
            [
                x + ce * ca * error_radial - sa * error_horizontal - se * ca * error_vertical,
                y + ce * sa * error_radial + ca * error_horizontal - se * sa * error_vertical,
                z + se * error_radial + ce * error_vertical,
            ]
        )
        if spec.dof == 3 or smr:
            return TrackerReading(
                TrackerStatus.OK, t_s, target, position_m=position, speed_class=speed_class
            )
        o_bias, o_vibration, o_white = self._orientation_weights
        rotation_error = spec.orientation_sigma_rad * (
            o_bias * self._orientation_bias
            + o_vibration * vibration[3:]
            + math.sqrt(o_white * o_white + dynamic) * white[3:]
        )
        m = np.eye(4)
        m[:3, :3] = T_world_reflector.rotation_matrix @ matrix_from_rotvec(rotation_error)
        m[:3, 3] = position
        pose = Pose.from_matrix_unchecked(
            m
        )  # a product of proper rotations; skip the 50 µs re-check
        return TrackerReading(
            TrackerStatus.OK,
            t_s,
            target,
            pose=pose,
            position_m=pose.position,
            speed_class=speed_class,
        )


def uncertainty_model(spec: TrackerSpec) -> TrackerModel:
    """The uncertainty model a simulated tracker states: the one it is built from."""
    o_split = spec.orientation_split if spec.dof == 6 else None
    cap = spec.adm_bias_cap_m if math.isfinite(spec.adm_bias_cap_m) else None
    return TrackerModel(
        model=spec.model,
        dof=6 if spec.dof == 6 else 3,
        source=f"simulated {spec.model} (devices.sim.tracker: the model it samples)",
        sample_rate_hz=spec.sample_rate_hz,
        radial_sigma_m=spec.radial_sigma[0],
        radial_sigma_ppm=spec.radial_sigma[1] * 1e6,
        lateral_sigma_m=spec.lateral_sigma[0],
        lateral_sigma_ppm=spec.lateral_sigma[1] * 1e6,
        radial_bias_sigma_max_m=cap,
        orientation_sigma_rad=spec.orientation_sigma_rad if spec.dof == 6 else None,
        position_split=spec.position_split,
        orientation_split=o_split,
        vibration_corner_hz=spec.vibration_corner_hz,
        vibration_damping=spec.vibration_damping,
    )
