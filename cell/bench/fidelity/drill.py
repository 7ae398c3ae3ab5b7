"""The thesis's drilling tests, run on the simulated drill and tracker (thesis 8.3, figs. 8.4-8.5).

As in the thesis, the 6DOF reflector sits on the robot's c2 mount and the bushing pose is
computed from it through the reflector-to-bushing relation (here exactly known); the robot
holds still, the drill feeds for 5 s of a 30 s record (19 < t < 24 s, fig. 8.4), and the
deviation is taken from the mean of the 4 s before the feed. The tracker's own noise is
part of what is measured, as it was in the thesis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from cell.se3 import rotvec_from_matrix, transform_from_rotvec
from devices.sim.drill import SimDrill
from devices.sim.tracker import LTD800, SimTracker

__all__ = ["DrillingResult", "drilling", "monitor"]

DT_S = 0.005
RECORD_S, SPINDLE_S, FEED_S, FEED_END_S = 30.0, 17.0, 19.0, 24.0
HOLES = 10
PRESSED_M = 0.5e-3  # how far the robot presses the spring-loaded bushing
# The bushing 4 m from the tracker, drilling down (z = −z_world), its x toward the tracker.
T_WORLD_BUSHING = np.array(
    [[-1.0, 0.0, 0.0, 4.0], [0.0, 1.0, 0.0, 0.2], [0.0, 0.0, -1.0, -0.4], [0.0, 0.0, 0.0, 1.0]]
)
# The reflector on c2, 0.3 m up the drill and 0.1 m aside, its z axis toward the tracker.
T_BUSHING_REFLECTOR = Pose.from_euler_zyx([0.05, 0.1, -0.3], 0.0, math.pi / 2, 0.0).matrix


def monitor(
    hole: int, compression_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Time (s), bushing position deviation (m) and rotation deviation (rad), as measured."""
    drill, tracker = SimDrill(seed=hole), SimTracker(LTD800, seed=hole)
    T_reflector_bushing = np.linalg.inv(T_BUSHING_REFLECTOR)
    every = round(1.0 / LTD800.sample_rate_hz / DT_S)
    times, measured = [], []
    for k in range(round(RECORD_S / DT_S)):
        t = k * DT_S
        drill.step(
            DT_S,
            spindle_on=t >= SPINDLE_S,
            feed_on=FEED_S <= t < FEED_END_S,
            compression_m=compression_m,
        )
        if k % every:
            continue
        d = drill.disturbance
        T_world_reflector = (
            T_WORLD_BUSHING @ transform_from_rotvec(d[3:], d[:3]) @ T_BUSHING_REFLECTOR
        )
        reading = tracker.sample(t, Pose.from_matrix_unchecked(T_world_reflector), np.zeros(3))
        if not reading.ok or reading.pose is None:
            raise RuntimeError(f"tracker lost the reflector while drilling: {reading.reason}")
        times.append(t)
        measured.append(reading.pose.matrix @ T_reflector_bushing)
    t_s = np.array(times)
    L = np.array(measured)
    before = (t_s >= FEED_S - 4.0) & (t_s < FEED_S)
    reference = L[before][:, :3, 3].mean(axis=0)
    R_reference = L[before][0][:3, :3]
    rotations = np.array([rotvec_from_matrix(m[:3, :3] @ R_reference.T) for m in L])
    rotations -= rotations[before].mean(axis=0)
    return t_s, L[:, :3, 3] - reference, rotations


@dataclass(frozen=True)
class DrillingResult:
    """Per hole, during the feed: peak position and rotation deviation, and mean drift."""

    pre_pressure: bool
    position_peak_m: NDArray[np.float64]  # max over axes and time of |deviation|
    rotation_peak_rad: NDArray[np.float64]
    drift_m: NDArray[np.float64]  # the largest axis of the mean deviation


def drilling(seed: int = 0, pre_pressure: bool = False, holes: int = HOLES) -> DrillingResult:
    """Drill ``holes`` holes, pressed on the plate or not, and measure each as fig. 8.4/8.5."""
    compression = PRESSED_M if pre_pressure else 0.0
    position, rotation, drift = [], [], []
    for hole in range(seed * holes, (seed + 1) * holes):
        t, dp, dr = monitor(hole, compression)
        feed = (t >= FEED_S) & (t <= FEED_END_S + 0.5)
        position.append(np.abs(dp[feed]).max())
        rotation.append(np.abs(dr[feed]).max())
        drift.append(np.abs(dp[feed].mean(axis=0)).max())
    return DrillingResult(pre_pressure, np.array(position), np.array(rotation), np.array(drift))
