"""The Bath seed's ballbar test without feedback, run on the simulated Bath cell (sec. 6, 9).

The robot after the seed's calibrations (sec. 3-5, `cell.bench.realtime_rig`), a 600 mm
ballbar about a pivot 1.1 m above the floor, the circle tilted 45° away from the robot; no
feedback. What the ballbar reads is compared with table 2, fig. 18 and fig. 31:

- one counter-clockwise circle at 1000 mm/min: RMS and 95th percentile of the deviation,
  the best-fit radius error (the seed: about 140 µm, 240 µm, more than 110 µm too large);
- a 30° arc through the reversals at 180° (where axes 2, 3 and 5 turn) at 250 and 1000
  mm/min: the spike's height against the arc's quadratic trend, which grows with the feed
  (fig. 31: "as speed increased, both the amplitude and the duration of the spike became
  larger").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.bench.ballbar import BATH_CELL, BallbarSetup, analyse
from cell.bench.realtime_rig import RealtimeRig
from cell.celldesc import load_cell
from cell.geometry import Pose
from cell.path import ToolPath, circle_in_plane
from cell.reversal import reversals
from devices.robot.realtime import PathPlan
from devices.sim.ballbar import SimBallbar

__all__ = ["BallbarFidelity", "ballbar_no_feedback"]

SPIKE_ARC_DEG = (165.0, 30.0)
"""Start and sweep of the arc through the reversals at 180° (axes 2, 3 and 5)."""


@dataclass(frozen=True)
class BallbarFidelity:
    rms_m: float
    p95_m: float
    radius_error_m: float
    spike_m: dict[float, float]  # feed mm/min → spike height, m


def _spike(e: NDArray[np.float64], a: NDArray[np.float64], windows: list[float]) -> float:
    """The largest departure within ±5° of a reversal from the arc's quadratic trend."""
    near = np.zeros(len(a), dtype=bool)
    for r in windows:
        near |= np.abs(np.angle(np.exp(1j * (a - r)))) <= math.radians(5.0)
    far = ~near if (~near).sum() > 10 else np.ones(len(a), dtype=bool)
    trend = np.polyval(np.polyfit(a[far], e[far], 2), a)
    return float(np.abs(e - trend)[near].max()) if near.any() else 0.0


def ballbar_no_feedback(
    seed: int = 0, feeds: tuple[float, float] = (250.0, 1000.0)
) -> BallbarFidelity:
    """Run the experiments above on the Bath cell drawn with ``seed``."""
    cell = load_cell(BATH_CELL)
    cell = cell.model_copy(update={"sim": cell.sim.model_copy(update={"seed": seed})})
    setup = BallbarSetup.bath()
    rig = RealtimeRig(cell)
    work = np.eye(4)
    work[:3, :3] = setup.tool_rotation
    work[:3, 3] = setup.centre_m
    ball = np.eye(4)
    ball[:3, 3] = rig.nominal_ball[:3, 3]
    calibration = rig.calibrate(work @ np.linalg.inv(ball))
    pivot_w = rig.T_world_base[:3, :3] @ setup.centre_m + rig.T_world_base[:3, 3]
    measured = rig.measure_fixed(pivot_w)
    centre = calibration.T_base_world[:3, :3] @ measured + calibration.T_base_world[:3, 3]
    T_flange_ball = calibration.T_flange_ball(np.eye(3))
    ballbar = SimBallbar(pivot_w, setup.radius_m, seed)
    v = np.cross(setup.normal, setup.start)

    def run(
        path: ToolPath, feed: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], list[float]]:
        rig.robot.move_j(Pose.from_matrix(path.start_pose @ np.linalg.inv(T_flange_ball)), 0.2)
        rig.settle()
        plan = PathPlan.sample(rig.robot.nominal, path, T_flange_ball, rig.robot.setpoint_rad, None)
        result = rig.run_path(path, T_flange_ball, feed / 60_000.0)
        e = np.array([ballbar.read(b) for b in result.ball_m])
        d = np.array([rig.T_world_base[:3, :3].T @ (b - pivot_w) for b in result.ball_m])
        a = np.unwrap(np.arctan2(d @ v, d @ setup.start))
        a0 = float(a[0])
        turns = [a0 + r.s_m / setup.radius_m for r in reversals(plan.joints, plan.s_m)]
        return e, a, turns

    e, a, turns = run(setup.circle(centre, 1.0), 1000.0)
    rms, p95, radius_error, _ = analyse(e, a, setup.radius_m, turns)
    start, sweep = SPIKE_ARC_DEG
    direction = Rotation.from_rotvec(setup.normal * math.radians(start)).apply(setup.start)
    arc = ToolPath.constant(
        [circle_in_plane(centre, setup.radius_m, setup.normal, direction, math.radians(sweep))],
        setup.tool_rotation,
    )
    spikes = {}
    for feed in feeds:
        e, a, turns = run(arc, feed)
        keep = a > a[0] + math.radians(3.0)  # the start from rest is not a reversal
        spikes[feed] = _spike(e[keep], a[keep], turns)
    return BallbarFidelity(rms, p95, radius_error, spikes)
