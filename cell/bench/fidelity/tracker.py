"""The thesis's tracker experiments, run on the simulated trackers (thesis 5.2, table 5.5).

Each function measures a fixed reflector the way the thesis did (or the way the
specification is stated) and returns the figures; `cell.bench.fidelity.table` turns them into
rows of docs/simulation-fidelity.md, and tests/sim/test_tracker_fidelity.py checks them.
A ``seed`` selects a block of independent tracker sessions (power-ups), so a figure is a
statistic over sessions, not the luck of one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from devices.sim.tracker import LTD800, SimTracker, TrackerSpec

__all__ = [
    "AccuracyResult",
    "AveragingResult",
    "StabilityResult",
    "averaging",
    "record",
    "reflector_at",
    "stability_at_4m",
    "two_sigma",
]

RECORD_S = 8.0  # fig. 5.9: an 8 s record at 100 Hz
SESSIONS = 20


def reflector_at(distance_m: float) -> Pose:
    """A reflector on the world x axis facing the tracker: x is radial, y and z lateral."""
    m = np.eye(4)
    m[:3, :3] = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    m[:3, 3] = [distance_m, 0.0, 0.0]
    return Pose.from_matrix(m)


def record(
    spec: TrackerSpec, session: int, seconds: float, pose: Pose
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions (m) and rotation errors (rotation vectors, rad) of a still reflector."""
    tracker = SimTracker(spec, seed=session)
    count = round(seconds * spec.sample_rate_hz)
    positions, rotations = np.empty((count, 3)), np.zeros((count, 3))
    inverse, still = pose.inv(), np.zeros(3)
    for k in range(count):
        reading = tracker.sample(k / spec.sample_rate_hz, pose, still)
        if not reading.ok or reading.position_m is None:
            raise RuntimeError(f"tracker lost a still reflector: {reading.reason}")
        positions[k] = reading.position_m
        if reading.pose is not None:
            rotations[k] = (inverse @ reading.pose).rotvec
    return positions, rotations


@dataclass(frozen=True)
class StabilityResult:
    """Figs. 5.9-5.10 at 4 m, per session: the 8 s spread and where the variance lies."""

    position_peak_m: NDArray[np.float64]  # max |deviation from the mean| over x, y, z
    angle_peak_rad: NDArray[np.float64]  # the same for the three angles
    fraction_below_1hz: NDArray[np.float64]  # of the position variance, from the FFT
    peak_frequency_hz: NDArray[np.float64]  # the FFT's largest bin, summed over x, y, z


def stability_at_4m(seed: int = 0, sessions: int = SESSIONS) -> StabilityResult:
    """The LTD800 on a reflector fixed at 4 m, 8 s at 100 Hz, as thesis 5.2 measured it."""
    pose = reflector_at(4.0)
    count = round(RECORD_S * LTD800.sample_rate_hz)
    frequencies = np.fft.rfftfreq(count, 1.0 / LTD800.sample_rate_hz)
    peaks_p, peaks_r, fractions, peak_hz = [], [], [], []
    for session in range(seed * sessions, (seed + 1) * sessions):
        positions, rotations = record(LTD800, session, RECORD_S, pose)
        deviation = positions - positions.mean(axis=0)
        peaks_p.append(np.abs(deviation).max())
        peaks_r.append(np.abs(rotations - rotations.mean(axis=0)).max())
        power = np.abs(np.fft.rfft(deviation, axis=0)) ** 2
        fractions.append(power[(frequencies > 0) & (frequencies <= 1.0)].sum() / power.sum())
        peak_hz.append(frequencies[np.argmax(power.sum(axis=1))])
    return StabilityResult(
        np.array(peaks_p), np.array(peaks_r), np.array(fractions), np.array(peak_hz)
    )


@dataclass(frozen=True)
class AveragingResult:
    """σ of N-sample means over σ/√N: 1 for white noise, more for coloured noise."""

    windows: tuple[int, ...]
    coloured: tuple[float, ...]  # the LTD800 model
    white: tuple[float, ...]  # the same σ, all of it white: the baseline of the same run


def _averaging_gains(
    spec: TrackerSpec, windows: tuple[int, ...], session: int, seconds: float
) -> tuple[float, ...]:
    positions, _ = record(spec, session, seconds, reflector_at(4.0))
    lateral = positions[:, 1] - positions[:, 1].mean()
    gains = []
    for window in windows:
        blocks = lateral[: len(lateral) // window * window].reshape(-1, window)
        gains.append(float(blocks.mean(axis=1).std() / (lateral.std() / math.sqrt(window))))
    return tuple(gains)


def averaging(
    seed: int = 0, windows: tuple[int, ...] = (10, 100), seconds: float = 200.0
) -> AveragingResult:
    """How much averaging N samples at 4 m helps, against a white-noise tracker of equal σ."""
    white_only = dataclasses.replace(LTD800, position_split=(0.815, 0.0, 0.185))
    session = 10_000 + seed
    return AveragingResult(
        windows,
        _averaging_gains(LTD800, windows, session, seconds),
        _averaging_gains(white_only, windows, session, seconds),
    )


@dataclass(frozen=True)
class AccuracyResult:
    """2σ over sessions of one static sample: per world coordinate and rotation axis."""

    distance_m: float
    speed_mps: float
    position_2sigma_m: NDArray[np.float64]  # x radial, y and z lateral
    rotation_2sigma_rad: NDArray[np.float64]


def two_sigma(
    spec: TrackerSpec,
    distance_m: float,
    speed_mps: float = 0.0,
    seed: int = 0,
    sessions: int = 1000,
) -> AccuracyResult:
    """The absolute error of a tracker: one sample in each of ``sessions`` fresh sessions."""
    pose = reflector_at(distance_m)
    velocity = np.array([0.0, speed_mps, 0.0])
    errors, rotations = np.empty((sessions, 3)), np.zeros((sessions, 3))
    inverse = pose.inv()
    first = 100_000 + seed * sessions
    for i in range(sessions):
        reading = SimTracker(spec, seed=first + i).sample(0.0, pose, velocity)
        if not reading.ok or reading.position_m is None:
            raise RuntimeError(f"tracker could not measure: {reading.reason}")
        errors[i] = reading.position_m - pose.position
        if reading.pose is not None:
            rotations[i] = (inverse @ reading.pose).rotvec
    return AccuracyResult(
        distance_m, speed_mps, 2.0 * errors.std(axis=0), 2.0 * rotations.std(axis=0)
    )
