"""``cell bench realtime``: the real-time loop's timing in the robot agent's process, wall clock.

The Bath cell's agents run as processes (`cell.launcher.SimCell`: router, PLC, robot and the
FARO ION tracker at 512 Hz); the controller side moves the robot to a circle's start, arms
the loop on the tracker's stream and commands the circle at a feed for at least
``duration_s``, then disarms the loop and prints what the robot agent measured:

- the period between cycles (the driver's 4 ms tick as its thread keeps it);
- the handler's own compute time (drain the samples, the law, the feed-forward);
- the cycles whose correction came back later than the driver's deadline (2 ms after the
  cycle's instant), which the robot then holds: the goal is at most 0.1 %;
- the latency from a tracker sample's instant (the tracker agent's clock, the same host's
  CLOCK_MONOTONIC) to the correction that used it, bus and tracker latency included.

The load of the machine (``/proc/loadavg``) is printed before and after: on a shared
machine the figures are only as good as the CPU the agents got.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from cell.bus import deploy_config, open_session
from cell.celldesc import load_cell
from cell.clients import CellClients, DeviceRefused
from cell.geometry import Pose
from cell.path import ToolPath, circle_in_plane
from cell.pose_model import PoseModel
from cell.protocol import RealtimeStart, RealtimeSummary
from cell.realtime import RealtimeConfig

__all__ = ["main", "run_timing"]

BATH_CELL = Path(__file__).resolve().parents[1] / "data" / "bath_cell.toml"


def load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text(encoding="utf-8").split()[:3])
    except OSError:
        return "unknown"


def run_timing(
    duration_s: float = 60.0, feed_mm_min: float = 1000.0, cell_file: Path | None = None
) -> tuple[RealtimeSummary, float]:
    """Run the loop over a path lasting at least ``duration_s``; its summary, the path's time.

    The loop works on the cell's nominal relations (no calibration): accuracy is not what
    this measures. The bench is the cell's controller: it takes the lease (its heartbeat
    from a sidecar process) and waits for the PLC's e-stop reset to reach it.
    """
    from cell.bench.ballbar import BallbarSetup
    from cell.launcher import SimCell

    cell = load_cell(cell_file or BATH_CELL)
    setup = BallbarSetup.bath()
    speed = feed_mm_min / 60_000.0
    turns = min(max(duration_s * speed / (2.0 * math.pi * setup.radius_m) + 0.02, 0.05), 2.0)
    path = ToolPath.constant(
        [
            circle_in_plane(
                setup.centre_m, setup.radius_m, setup.normal, setup.start, 2 * math.pi * turns
            )
        ],
        setup.tool_rotation,
    )
    assert cell.robot.base is not None
    assert cell.tracker.reflector_adapter is not None
    T_world_base = cell.robot.base.to_pose()
    T_flange_smr = cell.robot.mounts["c2"].to_pose() @ cell.tracker.reflector_adapter.to_pose()
    T_flange_ball = Pose.from_translation([0.0, 0.0, 0.20])
    request = RealtimeStart(
        config=RealtimeConfig(mode="path", release_m=5e-6),
        T_world_base=PoseModel.from_pose(T_world_base),
        T_flange_target=PoseModel.from_pose(T_flange_smr),
        tracker=cell.tracker.id,
    )
    with SimCell(cell) as simcell, open_session(
        deploy_config("controller"), cell_id=cell.id, name="bench", connect=[simcell.endpoint]
    ) as bus:  # fmt: skip
        clients = CellClients.connect(bus, cell, timeout_s=60.0)
        try:
            deadline = time.monotonic() + 30.0
            while clients.plc.estop_status().active:  # SimCell resets it at the PLC's panel
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the e-stop stays active: {clients.plc.estop_status()}")
                time.sleep(0.05)
            robot = clients.robot
            start = Pose.from_matrix(path.start_pose) @ T_flange_ball.inv()
            robot.move_j(start, speed_mps=0.2, timeout_s=120.0)
            robot.realtime_start(request)
            time.sleep(1.0)
            started = time.monotonic()
            try:
                robot.move_path(path, T_flange_ball, speed_mps=speed)
            except DeviceRefused as exc:  # the loop's stale stop: its summary says so
                print(f"the path ended early: {exc}", flush=True)
            path_s = time.monotonic() - started
            summary = robot.realtime_stop()
        finally:
            clients.close()
    return summary, path_s


def _ms(values: dict[str, float]) -> str:
    return " / ".join(
        f"{values[k] * 1e3:.3f}" for k in ("p50", "p99", "p99.9", "max") if k in values
    )


def main(
    duration_s: float = 60.0, feed_mm_min: float = 1000.0, cell_file: Path | None = None
) -> RealtimeSummary:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    before = load_average()
    console.print(f"load average before: {before} ({os.cpu_count()} CPUs)")
    summary, path_s = run_timing(duration_s, feed_mm_min, cell_file)
    after = load_average()
    late_share = summary.late_cycles / max(summary.cycles, 1)
    table = Table(
        title=f"Real-time loop timing in the robot agent's process ({path_s:.1f} s of path)"
    )
    table.add_column("what")
    table.add_column("p50 / p99 / p99.9 / max, ms", justify="right")
    table.add_row("cycle period (4 ms tick)", _ms(summary.period_s))
    table.add_row("handler compute time", _ms(summary.compute_s))
    table.add_row("tracker sample → correction", _ms(summary.latency_s))
    console.print(table)
    console.print(
        f"cycles {summary.cycles}, late (answer after the 2 ms deadline, correction held) "
        f"{summary.late_cycles} = {late_share * 100:.3f} % (goal ≤ 0.1 %), "
        f"stale {summary.stale_cycles}, dropped samples {summary.dropped_samples}; loop error RMS "
        f"{summary.error_rms_m * 1e6:.1f} µm (nominal calibration)"
    )
    console.print(f"load average after: {after}")
    if summary.stopped:
        console.print(f"[red]the loop stopped the path: {summary.stopped}[/red]")
    return summary
