"""Synthetic programs and measurements for the correction's tests."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cell.correction import Program

FEED_MPS = 1.72 / 60.0  # seed table 1: Vf = 1720 mm/min
CMM_HZ = 30.0  # seed 3.3.1: the C-track at 30 Hz
SIGMA_M = 0.05e-3  # seed 2.2.2: σ of the C-track


def arc_program(
    n_points: int = 40, accel_mps2: float | None = 2.0, approach_m: float = 0.015
) -> Program:
    """A straight approach, then an arc of 300 mm radius through 70°, in the xy-plane."""
    angles = np.linspace(math.radians(-35.0), math.radians(35.0), n_points - 1)
    arc = np.column_stack(
        [1.2 - 0.3 * (1.0 - np.cos(angles)), 0.3 * np.sin(angles), np.full_like(angles, 0.4)]
    )
    tangent = arc[1] - arc[0]
    start = arc[0] - approach_m * tangent / np.linalg.norm(tangent)
    return Program(np.vstack([start, arc]), FEED_MPS, accel_mps2)


def measure(
    program: Program,
    error: NDArray[np.float64] | None = None,
    *,
    t0_s: float = 2.0 + 0.0123,
    pause_before_s: float = 2.0,
    rate_hz: float = CMM_HZ,
    sigma_m: float = SIGMA_M,
    seed: int = 0,
    lag_m: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Samples of the program started at ``t0_s``: at rest ``pause_before_s`` before.

    ``error`` is a function of program time giving (m, 3) errors added to the path;
    ``lag_m`` puts the tool that far behind along the path while it moves, building up
    over the first half second as the tool enters the material.
    """
    rng = np.random.default_rng(seed)
    first = t0_s - pause_before_s
    t = first + np.arange(0.0, pause_before_s + program.duration_s + 1.0, 1.0 / rate_hz)
    tau = t - t0_s
    p = program.positions_at(tau)
    if lag_m:
        moving = (tau > 0.0) & (tau < program.duration_s)
        v = program.velocities_at(tau)
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        direction = np.where(speed > 0, v / np.maximum(speed, 1e-12), 0.0)
        build = np.clip(tau / 0.5, 0.0, 1.0)[:, None]
        p = p - lag_m * direction * moving[:, None] * build
    if error is not None:
        p = p + error(tau)
    return t, p + rng.normal(0.0, sigma_m, p.shape)
