"""``cell bench ballbar``: the Bath seed's ballbar test (sec. 6, 9) with and without the loop.

A 600 mm ballbar on a pivot 1.1 m above the floor, the circle tilted 45° away from the robot,
counter-clockwise then clockwise with a 4 s pause between (fig. 15), at 250, 500 and 1000
mm/min (table 1), on the Bath cell (`cell/data/bath_cell.toml`), in simulated time on the
in-process rig (`cell.bench.realtime_rig`). Each feed runs five modes:

- ``none``: no feedback, the robot on its own after the seed's calibrations;
- ``position``: the loop on the position error b = A − B;
- ``path``: on the path error (seed eqs. 8-13);
- ``path+asc``: path error and automatic speed control (seed 9);
- ``path+ff``: path error and the reversal feed-forward of `cell.reversal`, its backlash
  model identified from the ``path`` run's own record at the same feed.

The ballbar (`devices.sim.ballbar`, QC20-W) reads the truth. Per run: RMS and 95th
percentile of its deviation, the best-fit circle's radius error, the largest reversal
spike (the deviation from the circle's low harmonics, up to the 4th, averaged over 1° of the
circle, within ±5° of each joint reversal the plan predicts) and the cycle time (both
directions and the pause).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cell.bench.realtime_rig import Calibration, PathRun, RealtimeRig
from cell.celldesc import CellDescription, load_cell
from cell.geometry import Pose
from cell.path import ToolPath, circle_in_plane
from cell.realtime import RealtimeConfig
from cell.reversal import ReversalModel, combine, identify, reversals
from devices.robot.realtime import PathPlan
from devices.sim.ballbar import SimBallbar

__all__ = [
    "BATH_CELL",
    "FEEDS_MM_MIN",
    "MODES",
    "BallbarResult",
    "BallbarSetup",
    "analyse",
    "main",
    "run_ballbar",
]

BATH_CELL = Path(__file__).resolve().parents[1] / "data" / "bath_cell.toml"
FEEDS_MM_MIN = (250.0, 500.0, 1000.0)
MODES = ("none", "position", "path", "path+asc", "path+ff")
SPIKE_WINDOW_RAD = math.radians(5.0)
SPIKE_FILTER_RAD = math.radians(1.0)
"""The spike is read from the deviation averaged over 1° of the circle (10 mm of a 600 mm
ballbar), as ballbar software filters its data: the loop's noise, faster than that, would
otherwise set the maximum everywhere."""
HARMONICS = 4

CONFIGS: dict[str, RealtimeConfig] = {
    "position": RealtimeConfig(mode="position", release_m=5e-6),
    "path": RealtimeConfig(mode="path", release_m=5e-6),
    "path+asc": RealtimeConfig(mode="path", release_m=5e-6, asc=True),
    "path+ff": RealtimeConfig(mode="path", release_m=5e-6),
}
"""The loop per mode: the seed's 20 µm dead band, released at 5 µm once crossed."""


@dataclass(frozen=True)
class BallbarSetup:
    """Seed sec. 6.2: where the pivot stands and how the circle lies, in the robot base."""

    centre_m: NDArray[np.float64]  # the pivot as laid out, base frame
    radius_m: float
    normal: NDArray[np.float64]  # the circle's plane, base frame
    start: NDArray[np.float64]  # where the circles start, from the centre
    tool_rotation: NDArray[np.float64]  # the tool's orientation (base), constant
    pause_s: float = 4.0
    circles: int = 1  # per direction; the seed ran two

    @classmethod
    def bath(
        cls, radius_m: float = 0.6, tilt_rad: float = math.radians(45.0), circles: int = 1
    ) -> BallbarSetup:
        """1.1 m above the floor and 1.1 m out, tilted 45° away from the robot (fig. 16);
        the tool 60° off the plane's normal, down and away, which keeps the wrist clear of
        its singularity all round."""
        normal = np.array([-math.sin(tilt_rad), 0.0, math.cos(tilt_rad)])
        start = np.array([math.cos(tilt_rad), 0.0, math.sin(tilt_rad)])
        lean = math.radians(60.0)
        z = -normal * math.cos(lean) - np.array([0.0, 0.0, 1.0]) * math.sin(lean)
        z /= np.linalg.norm(z)
        x = np.array([0.0, 1.0, 0.0])
        y = np.cross(z, x)
        x = np.cross(y, z)
        return cls(
            np.array([1.1, 0.0, 1.1]),
            radius_m,
            normal,
            start,
            np.column_stack([x, y, z]),
            circles=circles,
        )

    def circle(self, centre_m: NDArray[np.float64], direction: float) -> ToolPath:
        sweep = direction * 2.0 * math.pi * self.circles
        return ToolPath.constant(
            [circle_in_plane(centre_m, self.radius_m, self.normal, self.start, sweep)],
            self.tool_rotation,
        )


@dataclass
class BallbarResult:
    feed_mm_min: float
    mode: str
    rms_m: float
    p95_m: float
    radius_error_m: float
    spike_m: float
    cycle_s: float
    deviations_m: NDArray[np.float64] = field(repr=False)
    angles_rad: NDArray[np.float64] = field(repr=False)
    loop_error_rms_m: float | None = None
    min_override: float | None = None
    identified: ReversalModel | None = field(default=None, repr=False)


def analyse(
    deviations_m: NDArray[np.float64],
    angles_rad: NDArray[np.float64],
    radius_m: float,
    reversal_angles_rad: Sequence[float],
) -> tuple[float, float, float, float]:
    """RMS, p95 of |deviation|, the best-fit radius error and the largest reversal spike."""
    e = np.asarray(deviations_m, dtype=float)
    a = np.asarray(angles_rad, dtype=float)
    rms = float(np.sqrt(np.mean(e**2)))
    p95 = float(np.percentile(np.abs(e), 95))
    points = np.column_stack([np.cos(a), np.sin(a)]) * (radius_m + e)[:, None]
    A = np.column_stack([2.0 * points, np.ones(len(points))])
    b = (points**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    radius_error = math.sqrt(c + cx * cx + cy * cy) - radius_m
    windows = np.zeros(len(a), dtype=bool)
    for r in reversal_angles_rad:
        d = np.angle(np.exp(1j * (a - r)))
        windows |= np.abs(d) <= SPIKE_WINDOW_RAD
    columns = [np.ones_like(a)]
    for k in range(1, HARMONICS + 1):
        columns += [np.cos(k * a), np.sin(k * a)]
    H = np.column_stack(columns)
    keep = ~windows if (~windows).sum() > 4 * HARMONICS else np.ones(len(a), dtype=bool)
    coef = np.linalg.lstsq(H[keep], e[keep], rcond=None)[0]
    residual = _smoothed(e - H @ coef, a)
    spike = float(np.abs(residual[windows]).max()) if windows.any() else 0.0
    return rms, p95, radius_error, spike


def _smoothed(values: NDArray[np.float64], angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """A moving average over `SPIKE_FILTER_RAD` of the circle (the samples are evenly spaced
    in angle at a constant feed)."""
    if len(values) < 3:
        return values
    step = float(np.median(np.abs(np.diff(np.unwrap(angles)))))
    width = max(1, round(SPIKE_FILTER_RAD / max(step, 1e-12)))
    kernel = np.ones(width) / width
    return np.convolve(values, kernel, mode="same")


def _plane_angle(
    setup: BallbarSetup,
    T_world_base: NDArray[np.float64],
    pivot_w: NDArray[np.float64],
    ball_w: NDArray[np.float64],
) -> float:
    d = T_world_base[:3, :3].T @ (ball_w - pivot_w)
    v = np.cross(setup.normal, setup.start)
    return math.atan2(float(d @ v), float(d @ setup.start))


def run_ballbar(
    rig: RealtimeRig,
    calibration: Calibration,
    setup: BallbarSetup,
    pivot_w: NDArray[np.float64],
    centre_base: NDArray[np.float64],
    feed_mm_min: float,
    mode: str,
    model: ReversalModel | None = None,
    seed: int = 0,
) -> BallbarResult:
    """One ballbar run (CCW, pause, CW) at ``feed_mm_min`` in ``mode``."""
    robot = rig.robot
    ballbar = SimBallbar(pivot_w, setup.radius_m, seed)
    speed = feed_mm_min / 60_000.0
    config = CONFIGS.get(mode)
    law = rig.law(config, calibration) if config is not None else None
    T_flange_ball = calibration.T_flange_ball(np.eye(3))
    deviations: list[float] = []
    angles: list[float] = []
    reversal_angles: list[float] = []
    outputs = []
    cycle = 0.0
    identified: list[ReversalModel] = []

    for k, direction in enumerate((1.0, -1.0)):
        path = setup.circle(centre_base, direction)
        start = path.start_pose @ np.linalg.inv(T_flange_ball)
        robot.move_j(Pose.from_matrix(start), 0.2)
        rig.settle(law)
        rig.wait(1.0, law)  # the loop converges at rest
        plan = PathPlan.sample(
            robot.nominal,
            path,
            T_flange_ball,
            robot.setpoint_rad,
            model if mode == "path+ff" else None,
            calibration.p_flange_smr,
        )
        for r in reversals(plan.joints, plan.s_m):
            reversal_angles.append(direction * r.s_m / setup.radius_m)
        run: PathRun = rig.run_path(path, T_flange_ball, speed, law, plan)
        cycle += run.duration_s
        if k == 0:
            rig.wait(setup.pause_s, law)
            cycle += setup.pause_s
        for ball in run.ball_m:
            deviations.append(ballbar.read(ball))
            angles.append(_plane_angle(setup, rig.T_world_base, pivot_w, ball))
        outputs += run.outputs
        if mode == "path" and run.outputs:
            corrections = np.array([o.translation_m - o.feed_forward_m for o in run.outputs])
            identified.append(
                identify(np.array(run.s_m), corrections, plan.joints, plan.s_m, plan.jacobians)
            )
    rig.settle(law)
    robot.fold_realtime_correction()  # the next run starts where this one left the robot
    e = np.array(deviations)
    a = np.array(angles)
    rms, p95, radius_error, spike = analyse(e, a, setup.radius_m, reversal_angles)
    loop = (
        np.array([np.linalg.norm(o.error_m) for o in outputs if o.measurements])
        if outputs
        else None
    )
    return BallbarResult(
        feed_mm_min,
        mode,
        rms,
        p95,
        radius_error,
        spike,
        cycle,
        e,
        a,
        float(np.sqrt(np.mean(loop**2))) if loop is not None and len(loop) else None,
        min(o.override for o in outputs) if outputs else None,
        combine(identified) if identified else None,
    )


def run_feed(
    cell_file: Path | None,
    seed: int | None,
    feed_mm_min: float,
    modes: Sequence[str],
    circles: int,
) -> tuple[list[BallbarResult], str]:
    """Every mode at one feed on a freshly calibrated Bath cell; its results and the
    calibration's summary. ``path+ff`` uses the model identified by the ``path`` run (which
    runs first if it is not asked for)."""
    cell: CellDescription = load_cell(cell_file or BATH_CELL)
    if seed is not None:
        cell = cell.model_copy(update={"sim": cell.sim.model_copy(update={"seed": seed})})
    setup = BallbarSetup.bath(circles=circles)
    rig = RealtimeRig(cell)
    work = np.eye(4)
    work[:3, :3] = setup.tool_rotation
    work[:3, 3] = setup.centre_m
    ball = np.eye(4)
    ball[:3, 3] = rig.nominal_ball[:3, 3]  # the tool point, the flange's orientation
    calibration = rig.calibrate(work @ np.linalg.inv(ball))
    pivot_w = rig.T_world_base[:3, :3] @ setup.centre_m + rig.T_world_base[:3, 3]
    measured = rig.measure_fixed(pivot_w)
    centre_base = calibration.T_base_world[:3, :3] @ measured + calibration.T_base_world[:3, 3]
    summary = (
        f"calibrated: T_world_base fit RMS {calibration.fit_rms_m * 1e6:.1f} µm over the work; "
        f"pivot measured {np.linalg.norm(measured - pivot_w) * 1e6:.1f} µm from its truth"
    )
    results: list[BallbarResult] = []
    model = None
    order = list(modes)
    if "path+ff" in order and "path" not in order:
        order.insert(order.index("path+ff"), "path")
    for mode in order:
        result = run_ballbar(
            rig, calibration, setup, pivot_w, centre_base, feed_mm_min, mode, model, cell.sim.seed
        )
        if mode == "path":
            model = result.identified
        if mode in modes:
            results.append(result)
    return results, summary


def main(
    cell_file: Path | None = None,
    feeds: Sequence[float] = FEEDS_MM_MIN,
    modes: Sequence[str] = MODES,
    circles: int = 1,
    seed: int | None = None,
    jobs: int = 1,
) -> list[BallbarResult]:
    """Run every feed (``jobs`` at a time, each in its own process) and print the table."""
    from concurrent.futures import ProcessPoolExecutor

    from rich.console import Console
    from rich.table import Table

    console = Console()
    started = time.perf_counter()
    results: list[BallbarResult] = []
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(run_feed, cell_file, seed, f, modes, circles) for f in feeds]
            outcomes = [future.result() for future in futures]
    else:
        outcomes = [run_feed(cell_file, seed, f, modes, circles) for f in feeds]
    for feed_results, summary in outcomes:
        console.print(summary)
        results += feed_results
    cell_seed = seed if seed is not None else load_cell(cell_file or BATH_CELL).sim.seed
    table = Table(title=f"Ballbar, Bath cell seed {cell_seed}, {circles} circle(s) each way")
    for column in (
        "feed mm/min",
        "mode",
        "RMS µm",
        "p95 µm",
        "radius err µm",
        "largest spike µm",
        "cycle s",
        "vs path",
    ):
        table.add_column(column, justify="right")
    for r in results:
        ref = next(
            (x for x in results if x.feed_mm_min == r.feed_mm_min and x.mode == "path"), None
        )
        extra = (
            f"{(r.cycle_s / ref.cycle_s - 1) * 100:+.1f} %"
            if ref is not None and r.mode != "none"
            else ""
        )
        table.add_row(
            f"{r.feed_mm_min:g}",
            r.mode,
            f"{r.rms_m * 1e6:.1f}",
            f"{r.p95_m * 1e6:.1f}",
            f"{r.radius_error_m * 1e6:+.1f}",
            f"{r.spike_m * 1e6:.1f}",
            f"{r.cycle_s:.1f}",
            extra,
        )
    console.print(table)
    console.print(f"wall time {time.perf_counter() - started:.0f} s")
    return results
