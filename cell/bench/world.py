"""Cost of the simulated cell's parts per call: tracker samples, PLC cycles, modules, drill, world.

The budget is the simulation's: one 4 ms step of robot + tracker must cost well under 1 ms,
a tracker sample well under 0.5 ms. Each row times ``calls`` calls one by one with
`time.perf_counter_ns` and gives the mean, median and 95th percentile in µs. On a shared
machine the tails are the machine's; compare medians.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from cell.celldesc import load_cell
from cell.geometry import Pose
from devices.sim.drill import SimDrill
from devices.sim.modules import SimModule
from devices.sim.plc import SimPlc
from devices.sim.robot import SimRobot
from devices.sim.tracker import ION, LTD800, SimTracker, TrackerSpec
from devices.sim.world import ROBOT_TICK_S, SimWorld

REFLECTOR_AT_4M = Pose.from_euler_zyx([4.0, 0.3, -0.2], math.pi, math.pi / 2, 0.0)


def _time(call: Callable[[int], object], calls: int) -> tuple[float, float, float]:
    """Mean, median and 95th percentile of one call, µs; the call gets its index."""
    samples = np.empty(calls)
    for k in range(calls):
        start = time.perf_counter_ns()
        call(k)
        samples[k] = time.perf_counter_ns() - start
    samples /= 1e3
    return float(samples.mean()), float(np.median(samples)), float(np.percentile(samples, 95))


def _tracker(spec: TrackerSpec, speed_mps: float) -> Callable[[int], object]:
    tracker = SimTracker(spec, seed=0)
    period = 1.0 / spec.sample_rate_hz
    velocity = np.array([0.0, speed_mps, 0.0])
    return lambda k: tracker.sample(k * period, REFLECTOR_AT_4M, velocity)


def _plc() -> Callable[[int], object]:
    plc = SimPlc(["hexapod-1", "pogo-1"], cycle_s=0.001, seed=0)
    return lambda k: plc.step(ROBOT_TICK_S)


def _module() -> Callable[[int], object]:
    module = SimModule("hexapod-1", "hexapod", REFLECTOR_AT_4M, seed=0)
    module.dock()
    module.command_unlock(True, 0.0)
    module.update_brake(1.0)
    T = module.matrix.copy()

    def drag(k: int) -> object:
        T[1, 3] += 0.002 * ROBOT_TICK_S  # 2 mm/s
        return module.follow(T, ROBOT_TICK_S)

    return drag


def _drill() -> Callable[[int], object]:
    drill = SimDrill(seed=0)
    return lambda k: drill.step(ROBOT_TICK_S, spindle_on=True, feed_on=True, compression_m=0.5e-3)


def _world(moving: bool) -> Callable[[int], object]:
    """A 4 ms step of the default cell with the simulated IRB4400, at rest or in MoveL."""
    world = SimWorld.from_cell(load_cell())
    world.step(0.2)
    robot = world.robot
    assert isinstance(robot, SimRobot)  # what SimWorld.from_cell builds
    start = robot.reported_flange_pose()
    away = Pose.from_translation([0.0, 0.2, 0.0]) @ start

    def step(k: int) -> object:
        if moving and not robot.moving:
            robot.move_l(away if robot.reported_flange_pose().position[1] < 0.1 else start, 0.1)
        world.step(ROBOT_TICK_S)
        return None

    return step


def main(calls: int = 2000) -> None:
    """Print the cost table."""
    from rich.console import Console
    from rich.table import Table

    rows: list[tuple[str, Callable[[int], object], str]] = [
        ("tracker sample, LTD800 6DOF, static", _tracker(LTD800, 0.0), "< 500"),
        ("tracker sample, LTD800 6DOF, 100 mm/s", _tracker(LTD800, 0.1), "< 500"),
        ("tracker sample, FARO ION 3DOF, static", _tracker(ION, 0.0), "< 500"),
        ("PLC, 4 ms = 4 EtherCAT cycles", _plc(), ""),
        ("module follow, docked hexapod dragged", _module(), ""),
        ("drill step, feeding with pre-pressure", _drill(), ""),
        ("world step 4 ms, robot at rest", _world(moving=False), "< 1000"),
        ("world step 4 ms, robot in MoveL", _world(moving=True), "< 1000"),
    ]
    table = Table(title=f"Simulated cell: cost per call, µs ({calls} calls each)")
    for column in ("part", "mean", "median", "p95", "budget"):
        table.add_column(column, justify="left" if column == "part" else "right")
    for name, call, budget in rows:
        mean, median, p95 = _time(call, calls)
        table.add_row(name, f"{mean:.1f}", f"{median:.1f}", f"{p95:.1f}", budget)
    Console(width=120).print(table)
