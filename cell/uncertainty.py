"""Measurement uncertainty at the controlled point P, from the tracker's stated model.

A tracker states how well it measures (`TrackerModel`): the σ of a coordinate along and
across the beam as a constant plus a term proportional to the range (ppm, µm/m), the σ of
its 6DOF reflector's orientation, and how that variance is made up: a **bias** constant over
a session (it never averages out), a **vibration** with a second-order low-pass spectrum
(thesis 5.2, fig. 5.10: most of the variance lies below 1 Hz) and **white** noise. The
simulated LTD800 publishes the model it is built from; a real driver states its datasheet.

`point_uncertainty` carries that model through the lever arm r from the reflector to P
(P's position error is δp + δθ × r) and through the averaging window (the vibration's
variance falls by `window_variance_ratio`, the white noise's by 1/N, the bias's not at
all) to U(P), the expanded uncertainty with coverage factor k = 2 (GUM):

- ``position_m``: k·σ along P's worst direction, the largest eigenvalue of P's position
  covariance (the datasheet's convention: table 5.5 gives "2σ of a coordinate");
- ``rotation_rad``: k·σ of the orientation about its worst axis;
- ``repeat_position_m`` / ``repeat_rotation_rad``: the same without the bias, what differs
  between two windows of one session. It is what the loop can resolve: below it a
  tolerance cannot be told from noise and the loop does not converge.

`choose_window` picks the averaging window from the spectrum. Everything is pure.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from cell.geometry import Pose

__all__ = [
    "COVERAGE_FACTOR",
    "DATASHEETS",
    "PointUncertainty",
    "TrackerModel",
    "choose_window",
    "datasheet",
    "point_uncertainty",
    "vibration_autocorrelation",
    "window_variance_ratio",
]

COVERAGE_FACTOR = 2.0
"""k of the expanded uncertainty U = k·u (GUM; ISO 14253-1 uses k = 2)."""

WINDOW_VARIANCE_TARGET = 0.5
"""`choose_window` keeps averaging until the vibration's variance is halved (see there)."""

WINDOW_STEP_S = 0.1
MAX_WINDOW_S = 5.0

Split = tuple[float, float, float]


class TrackerModel(BaseModel):
    """What a tracker states about its own measurement errors, 1σ, SI units.

    A static coordinate has σ = a + b·R at range R, radially (the distance meter) and
    laterally (the angle encoders); the variance splits into session bias, vibration and
    white noise. The radial bias is the distance meter's offset, at most
    ``radial_bias_sigma_max_m`` (the ADM's own accuracy). Orientation (6DOF only) has the
    same split.
    """

    # It arrives over the bus (the tracker's ``uncertainty`` answer): finite, bounded values.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    model: str = Field(min_length=1, max_length=128, description="the tracker model, e.g. LTD800")
    dof: Literal[3, 6]
    source: str = Field(min_length=1, max_length=4000, description="where the figures come from")
    sample_rate_hz: float = Field(
        gt=0.0, le=1e5, description="each sample covers one period (a window's samples)"
    )
    radial_sigma_m: float = Field(ge=0.0, description="a of σ = a + b·R along the beam")
    radial_sigma_ppm: float = Field(ge=0.0, description="b, µm per m of range")
    lateral_sigma_m: float = Field(ge=0.0, description="a across the beam")
    lateral_sigma_ppm: float = Field(ge=0.0, description="b across the beam, µm/m (µrad)")
    radial_bias_sigma_max_m: float | None = Field(
        None, gt=0.0, description="cap of the radial bias's σ (the distance meter's accuracy)"
    )
    orientation_sigma_rad: float | None = Field(
        None, ge=0.0, description="σ of each orientation angle of the 6DOF reflector"
    )
    position_split: Split = Field(description="variance fractions: bias, vibration, white")
    orientation_split: Split | None = None
    vibration_corner_hz: float = Field(gt=0.0, description="second-order low-pass corner")
    vibration_damping: float = Field(gt=0.0, description="its damping ratio ζ")

    @model_validator(mode="after")
    def _consistent(self) -> TrackerModel:
        for name in ("position_split", "orientation_split"):
            split = getattr(self, name)
            if split is None:
                continue
            if min(split) < 0.0 or abs(sum(split) - 1.0) > 1e-6:
                raise ValueError(
                    f"{name} (bias, vibration, white) must be fractions ≥ 0 summing to 1, "
                    f"got {split}"
                )
        if self.dof == 6 and (self.orientation_sigma_rad is None or self.orientation_split is None):
            raise ValueError("a 6DOF tracker model needs orientation_sigma_rad and its split")
        return self

    def sigma_m(self, range_m: float) -> tuple[float, float]:
        """Static 1σ of a radial and of a lateral coordinate at ``range_m``."""
        return (
            self.radial_sigma_m + self.radial_sigma_ppm * 1e-6 * range_m,
            self.lateral_sigma_m + self.lateral_sigma_ppm * 1e-6 * range_m,
        )

    def samples_in(self, window_s: float) -> int:
        """The samples a window of ``window_s`` holds (at least one)."""
        return max(1, round(window_s * self.sample_rate_hz))


class PointUncertainty(BaseModel):
    """U(P) of one window-mean measurement of P, coverage factor k (see the module doc)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_m: float = Field(ge=0.0, description="U of P's position, worst direction")
    rotation_rad: float | None = Field(None, ge=0.0, description="U of P's orientation")
    repeat_position_m: float = Field(ge=0.0, description="its part that varies between windows")
    repeat_rotation_rad: float | None = Field(None, ge=0.0)
    coverage_factor: float = Field(COVERAGE_FACTOR, gt=0.0)
    range_m: float = Field(ge=0.0, description="tracker to reflector")
    lever_m: float = Field(ge=0.0, description="reflector to P")
    window_s: float = Field(gt=0.0)
    samples: int = Field(ge=1)

    def summary(self) -> str:
        rot = f" / {self.rotation_rad * 1e6:.0f} µrad" if self.rotation_rad is not None else ""
        return (
            f"U(P) = {self.position_m * 1e6:.1f} µm{rot} (k = {self.coverage_factor:g}; "
            f"{self.range_m:.2f} m range, {self.lever_m * 1e3:.0f} mm lever, "
            f"{self.window_s:g} s window)"
        )


def vibration_autocorrelation(
    lag_s: NDArray[np.float64] | float, corner_hz: float, damping: float
) -> NDArray[np.float64]:
    """ρ(τ) of x'' + 2ζω·x' + ω²·x = ω²·w: e^(−ζω|τ|)·(cos ω_d τ + ζω/ω_d·sin ω_d|τ|).

    The normalised autocorrelation of a second-order low-pass process (ω = 2π·corner,
    ω_d = ω·√(1 − ζ²)); for ζ ≥ 1 the cosine and sine become their hyperbolic forms.
    """
    tau = np.abs(np.asarray(lag_s, dtype=float))
    omega = 2.0 * math.pi * corner_hz
    decay = np.exp(-damping * omega * tau)
    if damping < 1.0:
        wd = omega * math.sqrt(1.0 - damping * damping)
        return decay * (np.cos(wd * tau) + damping * omega / wd * np.sin(wd * tau))
    if damping == 1.0:
        return decay * (1.0 + omega * tau)
    wh = omega * math.sqrt(damping * damping - 1.0)
    return decay * (np.cosh(wh * tau) + damping * omega / wh * np.sinh(wh * tau))


def window_variance_ratio(
    window_s: float, corner_hz: float, damping: float, sample_rate_hz: float
) -> float:
    """Var(mean of N samples) / Var(one sample) of the vibration, N = window · rate.

    Exact for samples taken every 1/rate: (N + 2·Σ_k (N − k)·ρ(k/rate)) / N². It is 1 for a
    window short against the vibration's period (the mean is a snapshot) and falls as
    ≈ 4ζ/(ω·T) for long ones.
    """
    if not (window_s > 0.0 and sample_rate_hz > 0.0):
        raise ValueError(
            f"window_s and sample_rate_hz must be positive, got {window_s}, {sample_rate_hz}"
        )
    n = max(1, round(window_s * sample_rate_hz))
    if n == 1:
        return 1.0
    k = np.arange(1, n, dtype=float)
    rho = vibration_autocorrelation(k / sample_rate_hz, corner_hz, damping)
    return float((n + 2.0 * np.sum((n - k) * rho)) / (n * n))


def choose_window(model: TrackerModel) -> float:
    """The averaging window for one measurement, from the tracker's vibration spectrum.

    The shortest window (in 0.1 s steps, at most 5 s) whose mean halves the vibration's
    variance. Below it a window is little more than a snapshot of the vibration (0.5 s at
    the LTD800's 0.4 Hz corner keeps 90 % of it); beyond it the mean improves only as
    1/T, like white noise, so each further halving doubles the time per measurement, while
    the bias, most of the variance, does not average at all.
    """
    steps = round(MAX_WINDOW_S / WINDOW_STEP_S)
    for i in range(1, steps + 1):
        window = round(i * WINDOW_STEP_S, 10)
        ratio = window_variance_ratio(
            window, model.vibration_corner_hz, model.vibration_damping, model.sample_rate_hz
        )
        if ratio <= WINDOW_VARIANCE_TARGET:
            return window
    return MAX_WINDOW_S


def _beam_axes(position_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows: radial, horizontal and vertical unit vectors of the beam to ``position_m``."""
    x, y, z = (float(v) for v in position_m)
    distance = math.sqrt(x * x + y * y + z * z)
    azimuth = math.atan2(y, x)
    elevation = math.asin(max(-1.0, min(1.0, z / distance)))
    sa, ca = math.sin(azimuth), math.cos(azimuth)
    se, ce = math.sin(elevation), math.cos(elevation)
    return np.array([[ce * ca, ce * sa, se], [-sa, ca, 0.0], [-se * ca, -se * sa, ce]])


def _parts(split: Split, ratio: float, samples: int) -> tuple[float, float]:
    """(bias, random) variance fractions left in a window mean."""
    bias, vibration, white = split
    return bias, vibration * ratio + white / samples


def point_uncertainty(
    model: TrackerModel,
    T_world_reflector: Pose,
    T_reflector_P: Pose,
    window_s: float,
    coverage_factor: float = COVERAGE_FACTOR,
) -> PointUncertainty:
    """U(P) of a window-mean measurement of P = T_world_reflector · T_reflector_P, static.

    The reflector's position error has covariance Σ_p (beam axes: radial, two lateral);
    its orientation error δθ (in the reflector frame) is isotropic with σ_θ², so P's
    position error δp + δθ × r (r the lever in world) has Σ_P = Σ_p + σ_θ²·(‖r‖²·I − r·rᵀ),
    and P's orientation error is δθ itself. Bias, vibration and white parts are
    independent; the window leaves the bias, `window_variance_ratio` of the vibration and
    1/N of the white noise.
    """
    if not window_s > 0.0:
        raise ValueError(f"window_s must be positive, got {window_s}")
    position = T_world_reflector.position
    range_m = float(np.linalg.norm(position))
    if not range_m > 0.0:
        raise ValueError("the reflector cannot be at the tracker's origin")
    samples = model.samples_in(window_s)
    ratio = window_variance_ratio(
        window_s, model.vibration_corner_hz, model.vibration_damping, model.sample_rate_hz
    )
    axes = _beam_axes(position)
    sigma_radial, sigma_lateral = model.sigma_m(range_m)
    bias_share, random_share = _parts(model.position_split, ratio, samples)
    radial_bias = bias_share * sigma_radial**2
    if model.radial_bias_sigma_max_m is not None:
        radial_bias = min(radial_bias, model.radial_bias_sigma_max_m**2)
    bias_var = np.array([radial_bias, bias_share * sigma_lateral**2, bias_share * sigma_lateral**2])
    random_var = random_share * np.array([sigma_radial**2, sigma_lateral**2, sigma_lateral**2])
    lever = T_world_reflector.rotation_matrix @ T_reflector_P.position
    lever_m = float(np.linalg.norm(lever))
    arm = lever_m**2 * np.eye(3) - np.outer(lever, lever)

    def covariance(axis_var: NDArray[np.float64], angle_var: float) -> NDArray[np.float64]:
        return axes.T @ np.diag(axis_var) @ axes + angle_var * arm

    angle_bias = angle_random = 0.0
    rotation = repeat_rotation = None
    if model.dof == 6:
        assert model.orientation_sigma_rad is not None
        assert model.orientation_split is not None
        o_bias, o_random = _parts(model.orientation_split, ratio, samples)
        sigma_o2 = model.orientation_sigma_rad**2
        angle_bias, angle_random = o_bias * sigma_o2, o_random * sigma_o2
        rotation = coverage_factor * math.sqrt(angle_bias + angle_random)
        repeat_rotation = coverage_factor * math.sqrt(angle_random)
    total = covariance(bias_var + random_var, angle_bias + angle_random)
    repeat = covariance(random_var, angle_random)
    return PointUncertainty(
        position_m=coverage_factor * math.sqrt(max(float(np.linalg.eigvalsh(total)[-1]), 0.0)),
        rotation_rad=rotation,
        repeat_position_m=coverage_factor
        * math.sqrt(max(float(np.linalg.eigvalsh(repeat)[-1]), 0.0)),
        repeat_rotation_rad=repeat_rotation,
        coverage_factor=coverage_factor,
        range_m=range_m,
        lever_m=lever_m,
        window_s=window_s,
        samples=samples,
    )


LTD800 = TrackerModel(
    model="LTD800",
    dof=6,
    source=(
        "Leica LTD800, thesis table 5.5 (±10 ppm 2σ of a static coordinate, taken as "
        "σ = 4.75 ppm; ADM ±25 µm 2σ; orientation ±0.02° 2σ, taken as σ = 0.0095°; 100 Hz) "
        "and figs. 5.9-5.10 (8 s stability at 4 m, variance below 1 Hz), split as "
        "docs/simulation-fidelity.md measures it"
    ),
    sample_rate_hz=100.0,
    radial_sigma_m=0.0,
    radial_sigma_ppm=4.75,
    lateral_sigma_m=0.0,
    lateral_sigma_ppm=4.75,
    radial_bias_sigma_max_m=12.5e-6,
    orientation_sigma_rad=math.radians(0.0095),
    position_split=(0.815, 0.16, 0.025),
    orientation_split=(0.55, 0.42, 0.03),
    vibration_corner_hz=0.4,
    vibration_damping=0.4,
)
"""The LTD800 as the thesis characterises it (and as the simulated LTD800 is built)."""

ION = TrackerModel(
    model="ION",
    dof=3,
    source=(
        "FARO ION, Bath paper sec. 2 (distance MPE 10 µm + 0.5 µm/m taken as 2σ; 512 Hz); "
        "transverse MPE 15 µm + 6 µm/m assumed; split 50/30/20 % assumed"
    ),
    sample_rate_hz=512.0,
    radial_sigma_m=5e-6,
    radial_sigma_ppm=0.25,
    lateral_sigma_m=7.5e-6,
    lateral_sigma_ppm=3.0,
    position_split=(0.5, 0.3, 0.2),
    vibration_corner_hz=0.4,
    vibration_damping=0.4,
)
"""The FARO ION with an SMR, position only."""

_CTRACK_WHITE = 0.8  # share of the variance that is white: σ_white = 0.05 mm exactly

CTRACK = TrackerModel(
    model="C-track",
    dof=6,
    source=(
        "Creaform C-track, seed 002 2.2.2 and 3.3.1 (σ = 0.05 mm per coordinate sample to "
        "sample, taken as the white part; accuracy ±0.15 mm; 30 Hz); a session bias of "
        "0.025 mm 1σ and 0.1 mrad white in orientation assumed (devices.sim.cmm)"
    ),
    sample_rate_hz=30.0,
    radial_sigma_m=0.05e-3 / math.sqrt(_CTRACK_WHITE),
    radial_sigma_ppm=0.0,
    lateral_sigma_m=0.05e-3 / math.sqrt(_CTRACK_WHITE),
    lateral_sigma_ppm=0.0,
    orientation_sigma_rad=0.1e-3 / math.sqrt(_CTRACK_WHITE),
    position_split=(1.0 - _CTRACK_WHITE, 0.0, _CTRACK_WHITE),
    orientation_split=(1.0 - _CTRACK_WHITE, 0.0, _CTRACK_WHITE),
    vibration_corner_hz=0.4,  # no vibration part; the corner is only a placeholder
    vibration_damping=0.4,
)
"""The optical CMM of seed 002, as the simulated C-track is built."""

DATASHEETS: dict[str, TrackerModel] = {"LTD800": LTD800, "ION": ION, "C-track": CTRACK}
"""The stated model of each tracker a cell description may name (``[tracker] model``)."""


def datasheet(model: str) -> TrackerModel:
    """The stated uncertainty model of a tracker model the cell description names."""
    try:
        return DATASHEETS[model]
    except KeyError:
        known = ", ".join(sorted(DATASHEETS))
        raise ValueError(f"no uncertainty model for tracker {model!r}; known: {known}") from None
