"""``cell bench drill-grid``: the Bath seed's block drilling (sec. 7) with and without the loop.

Sec. 7.1: 25 holes in a 5 × 5 pattern, 10 mm apart, 35 mm deep at 240 mm/min, in blocks at
four robot positions; each block's pose measured with the tracker first and the programs
made from it. Here, on the Bath cell in simulated time (`cell.bench.realtime_rig`), the
drill points down into a block on a table at each of four places in front of the robot,
after the seed's calibrations (sec. 3-5). Per mode:

- ``none``: the robot on its own, positioned through the calibrated T_world_base;
- ``3dof``: the path-error loop on the FARO ION (the seed's set-up) from the approach
  through the feed;
- ``6dof``: the same loop with the Leica LTD800's 6DOF reflector correcting orientation
  too (beyond the seed).

The hole is where the true drill tip runs through the block: its position error is the
mean lateral offset of the tip from the planned axis over the feed (the hole's centre
line), its normality the angle of the true drill axis to the block's normal. The thrust of
the cut pushes the tool back along its axis (`THRUST_N`, assumed) through the robot's
compliance.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cell.bench.realtime_rig import Calibration, RealtimeRig
from cell.celldesc import CellDescription, load_cell
from cell.geometry import Pose
from cell.path import Line, ToolPath
from cell.realtime import RealtimeConfig

__all__ = ["BLOCKS_BASE_M", "MODES", "DrillResult", "main", "run_grid"]

BATH_CELL = Path(__file__).resolve().parents[1] / "data" / "bath_cell.toml"
MODES = ("none", "3dof", "6dof")
BLOCKS_BASE_M = ((1.15, -0.30, 0.95), (1.15, 0.30, 0.95), (1.35, -0.20, 0.75), (1.35, 0.20, 0.75))
"""The blocks' top faces in the robot base (sec. 7.1, fig. 20: four robot positions)."""
PITCH_M = 0.010
GRID = 5
DEPTH_M = 0.035
FEED_MPS = 240.0 / 60_000.0
CLEARANCE_M = 0.005
DRILL_LENGTH_M = 0.12
"""The drill's tip out of the spindle's face (10 mm carbide drill in an ER20 collet)."""
THRUST_N = 60.0
"""Assumed thrust of a 10 mm two-flute drill in epoxy tooling block at 6500 rpm and
0.037 mm per revolution; it acts while the tip is in the block."""
LOOP = RealtimeConfig(mode="path", release_m=5e-6)


@dataclass
class DrillResult:
    mode: str
    position_errors_m: list[float] = field(default_factory=list)
    normality_rad: list[float] = field(default_factory=list)
    drill_s: float = 0.0

    def stats(self) -> dict[str, float]:
        e = np.array(self.position_errors_m)
        n = np.array(self.normality_rad)
        return {
            "p50": float(np.percentile(e, 50)),
            "p95": float(np.percentile(e, 95)),
            "max": float(e.max()),
            "normality_p95": float(np.percentile(n, 95)),
            "holes": float(len(e)),
        }


def _tool_down() -> NDArray[np.float64]:
    """The drill axis along base −z; flange y toward the tracker (base +x), so that the SMR
    on its nest faces the beam."""
    z = np.array([0.0, 0.0, -1.0])
    y = np.array([1.0, 0.0, 0.0])
    return np.column_stack([np.cross(y, z), y, z])


def _block_truth(rig: RealtimeRig, corner_base: Sequence[float], k: int) -> NDArray[np.float64]:
    """A block as it truly stands: its top face's corner (world), turned a little on the table."""
    rng = np.random.default_rng(1000 + k)
    T = np.eye(4)
    T[:3, :3] = Pose.from_rotvec([0, 0, 0], rng.normal(0.0, [2e-3, 2e-3, 0.02])).rotation_matrix
    T[:3, 3] = corner_base
    return rig.T_world_base @ T


def _measured_block(rig: RealtimeRig, T_world_block: NDArray[np.float64]) -> NDArray[np.float64]:
    """The block's pose from three SMR points on its face (the seed probed its faces)."""
    points = []
    for local in ((0.0, 0.0), (0.06, 0.0), (0.0, 0.06)):
        p = T_world_block[:3, :3] @ np.array([local[0], local[1], 0.0]) + T_world_block[:3, 3]
        points.append(rig.measure_fixed(p, seconds=1.0))
    o, a, b = points
    x = (a - o) / np.linalg.norm(a - o)
    z = np.cross(x, b - o)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = o
    return T


def run_grid(
    rig: RealtimeRig,
    calibration: Calibration,
    mode: str,
    blocks: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
    config: RealtimeConfig | None,
) -> DrillResult:
    """Drill every block's 25 holes in ``mode``; ``blocks`` are (true, measured) T_world_block."""
    robot = rig.robot
    result = DrillResult(mode)
    rotation = _tool_down()
    T_flange_tip = calibration.T_flange_ball(np.eye(3))
    law = rig.law(config, calibration) if config is not None else None
    T_base_world = calibration.T_base_world
    started = robot.time_s
    for T_true, T_measured in blocks:
        for i in range(GRID):
            for j in range(GRID):
                local = np.array([0.01 + PITCH_M * i, 0.01 + PITCH_M * j, 0.0])
                # the programmed hole: on the measured block, drilled along −z of the base
                entry_w = T_measured[:3, :3] @ local + T_measured[:3, 3]
                entry = T_base_world[:3, :3] @ entry_w + T_base_world[:3, 3]
                above = entry + np.array([0.0, 0.0, CLEARANCE_M])
                bottom = entry - np.array([0.0, 0.0, DEPTH_M])
                start = np.eye(4)
                start[:3, :3] = rotation
                start[:3, 3] = above
                robot.move_j(Pose.from_matrix(start @ np.linalg.inv(T_flange_tip)), 0.2)
                rig.settle(law)
                path = ToolPath.constant([Line(above, bottom)], rotation)
                tips: list[NDArray[np.float64]] = []
                axes: list[NDArray[np.float64]] = []

                def cut(
                    run: object,
                    T_true: NDArray[np.float64] = T_true,
                    tips: list[NDArray[np.float64]] = tips,
                    axes: list[NDArray[np.float64]] = axes,
                ) -> None:
                    """The thrust while the tip is in the block; the tip's truth."""
                    T_tip = rig.true_target("ball")  # its z points back up the tool
                    depth = float((T_true[:3, 3] - T_tip[:3, 3]) @ T_true[:3, 2])
                    inside = depth > 0.0  # below the face (the block's z is up)
                    up = rig.T_world_base[:3, :3].T @ T_tip[:3, 2]
                    robot.set_external_wrench(THRUST_N * up if inside else np.zeros(3), np.zeros(3))
                    if inside:
                        tips.append(T_tip[:3, 3].copy())
                        axes.append(-T_tip[:3, 2])

                rig.run_path(path, T_flange_tip, FEED_MPS, law, on_tick=cut)
                robot.set_external_wrench(np.zeros(3), np.zeros(3))
                back = np.eye(4)
                back[:3, :3] = rotation
                back[:3, 3] = above
                robot.move_l(Pose.from_matrix(back @ np.linalg.inv(T_flange_tip)), 0.05)
                rig.settle(law)
                planned = T_true[:3, :3] @ local + T_true[:3, 3]  # where the hole belongs
                normal = -T_true[:3, 2]
                if tips:
                    offsets = np.array(tips) - planned
                    lateral = offsets - np.outer(offsets @ normal, normal)
                    result.position_errors_m.append(float(np.linalg.norm(lateral.mean(axis=0))))
                    axis = np.mean(axes, axis=0)
                    axis /= np.linalg.norm(axis)
                    result.normality_rad.append(math.acos(min(1.0, float(axis @ normal))))
    result.drill_s = robot.time_s - started
    robot.fold_realtime_correction()
    return result


def run_mode(cell_file: Path | None, mode: str, blocks: int) -> DrillResult:
    """One mode on a freshly calibrated Bath cell (with the LTD800 for ``6dof``)."""
    cell: CellDescription = load_cell(cell_file or BATH_CELL)
    if mode == "6dof":
        cell = cell.model_copy(
            update={"tracker": cell.tracker.model_copy(update={"model": "LTD800"})}
        )
    rig = RealtimeRig(cell, ball_offset_m=DRILL_LENGTH_M)
    work = np.eye(4)
    work[:3, :3] = _tool_down()
    centre = np.mean(np.array(BLOCKS_BASE_M[:blocks]), axis=0)
    work[:3, 3] = centre + np.array([0.03, 0.03, 0.01])
    tip = np.eye(4)
    tip[:3, 3] = rig.nominal_ball[:3, 3]
    calibration = rig.calibrate(work @ np.linalg.inv(tip), spread_m=0.35)
    placed = []
    for k, corner in enumerate(BLOCKS_BASE_M[:blocks]):
        T_true = _block_truth(rig, corner, k)
        placed.append((T_true, _measured_block(rig, T_true)))
    config = None if mode == "none" else LOOP.model_copy(update={"rotation": mode == "6dof"})
    return run_grid(rig, calibration, mode, placed, config)


def main(
    cell_file: Path | None = None, modes: Sequence[str] = MODES, blocks: int = 4, jobs: int = 1
) -> list[DrillResult]:
    from concurrent.futures import ProcessPoolExecutor

    from rich.console import Console
    from rich.table import Table

    console = Console()
    started = time.perf_counter()
    cell: CellDescription = load_cell(cell_file or BATH_CELL)
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(run_mode, cell_file, m, blocks) for m in modes]
            results = [future.result() for future in futures]
    else:
        results = [run_mode(cell_file, m, blocks) for m in modes]
    table = Table(title=f"Drill grid: {blocks} blocks of 5×5 holes, Bath cell seed {cell.sim.seed}")
    for column in ("mode", "holes", "position p50 mm", "p95 mm", "max mm", "normality p95 °"):
        table.add_column(column, justify="right")
    for r in results:
        s = r.stats()
        table.add_row(
            r.mode,
            f"{int(s['holes'])}",
            f"{s['p50'] * 1e3:.3f}",
            f"{s['p95'] * 1e3:.3f}",
            f"{s['max'] * 1e3:.3f}",
            f"{math.degrees(s['normality_p95']):.4f}",
        )
    console.print(table)
    console.print(f"wall time {time.perf_counter() - started:.0f} s")
    return results
