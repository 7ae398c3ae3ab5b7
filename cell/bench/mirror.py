"""``cell bench mirror``: seed 002's off-line mirror correction on the simulated machining cell.

The machining cell (`cell/data/machining_cell.toml`) trims 380 mm of the edge of a composite
ring with the seed's cutting forces, watched by the C-track model at 30 Hz, σ = 0.05 mm.
For each of ten seeded parts (their stock varies along the edge), in simulated time, in
this process (`devices.sim.world.SimWorld`), the robot machines:

1. the raw program (the CAM contour, 40 points at 1720 mm/min, a 2 s pause at its start);
2. the naive mirror of run 1: every point moved against the raw measured error at its time;
3. the seed's correction of run 1: the error smoothed by zone-wise regression (3.3);
4. the seed's second pass, from run 3's measurement (the correction applied again);
5. a second pass with the error's response to the program identified from runs 1 and 3
   (beyond the seed: the changed cutting force is accounted for).

Each run cuts a fresh copy of the same part (the same stock), with its own CMM noise. The
figures are the simulation's truth: the true tool tip against the program at the same time
(seed table 2's indicators: mean error per axis and its vector, RMS per axis and vector),
on the time base the seed's pause gives a noise-free sensor; and the machined edge's radius
error along the stock's arc, what the seed's ATOS scan measured (4.3). Before the runs the
cell is referenced as the seed's was (5: by the robot, with the CMM): T_world_base is the
best rigid fit of the CMM's tool tip to the robot's at poses about the path.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rich.console import Console
from rich.table import Table

from cell.calibration.rigid_fit import kabsch
from cell.celldesc import CellDescription, load_cell
from cell.controller.progress import terminal_console
from cell.correction import (
    Program,
    SmoothedError,
    by_correlation,
    by_pause,
    deviation,
    error_stats,
    identify_response,
    mirror,
    newton,
    path_frames,
    share_removed,
    smooth,
)
from cell.geometry import Pose
from cell.path import ToolPath
from cell.tasks.polyline import PATH_ZONE_M
from devices.sim.cmm import CTRACK_SIGMA_M
from devices.sim.machining import machining_spec
from devices.sim.robot import SimRobot
from devices.sim.tracker import SimTracker, TrackerReading, tracker_spec
from devices.sim.world import SimWorld

__all__ = [
    "CELL_FILE",
    "FEED_MPS",
    "MachiningRun",
    "contour_points",
    "main",
    "run_program",
]

CELL_FILE = Path(__file__).resolve().parents[1] / "data" / "machining_cell.toml"
FEED_MPS = 1.72 / 60.0  # seed table 1: Vf = 1720 mm/min
PATH_ACCEL_MPS2 = 2.0  # the simulated controller's path acceleration (devices.sim.robot)
PAUSE_S = 2.0  # seed 3.3.1: the synchronisation pause
N_POINTS = 40  # seed 3.3.4: the NC program's 40 points
ENTRY_M = 0.024  # the path starts and ends this far (arc) outside the stock
BELOW_M = 0.004  # the cutter's tip below the laminate: it cuts through its thickness
CHAIN_SIGMA_M = 0.02e-3
"""1σ per axis of the CMM's calibrated target-to-tip relation (assumption: the C-track's
tool is probed in; the seed trusts it to its ±0.15 mm)."""
SPINUP_S = 1.5
TICK_S = 0.004


def contour_points(cell: CellDescription, n_points: int = N_POINTS) -> list[Pose]:
    """The CAM program: the tool centre on the part's edge offset by the cutter's radius.

    ``n_points`` poses of the cutter's tip (world) on an arc from ``ENTRY_M`` before the
    stock to as far after it, the tool pointing down, its frame as the robot's ready pose
    (the CMM's target faces the CMM).
    """
    spec = machining_spec(cell.sim.machining, cell.sim.seed)
    part, cutting = spec.part, spec.cutting
    radius = part.radius_m + 0.5 * cutting.tool_diameter_m
    margin = ENTRY_M / radius
    angles = np.linspace(
        math.radians(part.start_deg) - margin, math.radians(part.end_deg) + margin, n_points
    )
    z = part.z_top_m - part.thickness_m - BELOW_M
    cx, cy = part.centre_m
    down = (0.0, 0.0, 1.0, 0.0)  # tool z down, x towards the CMM (world −x)
    return [
        Pose.from_quat([cx + radius * math.cos(a), cy + radius * math.sin(a), z], down)
        for a in angles
    ]


def contour_program(cell: CellDescription, n_points: int = N_POINTS) -> Program:
    """`contour_points` as a program at the seed's feed, its machining part the points where
    the cutter is fully in the stock (seed 4: only that part is corrected)."""
    points = contour_points(cell, n_points)
    positions = np.array([p.position for p in points])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    diameter = machining_spec(cell.sim.machining, cell.sim.seed).cutting.tool_diameter_m
    inside = np.flatnonzero(
        (arc >= ENTRY_M + diameter - 1e-9) & (arc <= arc[-1] - ENTRY_M - diameter + 1e-9)
    )
    return Program(
        positions,
        FEED_MPS,
        PATH_ACCEL_MPS2,
        np.array([p.rotation_matrix for p in points]),
        cut=(int(inside[0]), int(inside[-1])),
    )


def contour_task_xml(cell: CellDescription) -> str:
    """tasks/contour.xml: the CAM program of `contour_program` as a task file (mm).

    The cell calibrated with the CMM (thesis 6.1.1) above the part, the tip above the first
    point, the path (the tool down to it at the approach speed, the pause, the cut with the
    spindle running), and back up above the last point.
    """
    program = contour_program(cell)
    assert program.cut is not None
    points = contour_points(cell)

    def pose(p: Pose, indent: str) -> str:
        x, y, z = (1e3 * v for v in p.position)
        q = p.quat
        return (
            f'{indent}<position x="{x:.3f}" y="{y:.3f}" z="{z:.3f}"/>'
            f'<quaternion q0="{q[0]:.7g}" q1="{q[1]:.7g}" q2="{q[2]:.7g}" q3="{q[3]:.7g}"/>'
        )

    above = Pose.from_translation([0.0, 0.0, 0.05])
    # The calibration's poses are of c2, about where it is with the tip 150 mm above the
    # middle of the path: ±100 mm keeps the cutter clear of the part.
    assert cell.robot.chuck_capto is not None
    assert cell.spindle is not None
    assert cell.spindle.tcp is not None
    T_flange_tcp = (
        cell.robot.mounts["chuck"].to_pose()
        @ cell.robot.chuck_capto.to_pose()
        @ cell.spindle.tcp.to_pose()
    )
    middle = Pose.from_translation([0.0, 0.0, 0.15]) @ points[len(points) // 2]
    centre = middle @ T_flange_tcp.inv() @ cell.robot.mounts["c2"].to_pose()
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<!-- Calibrate the machining cell with its CMM, then trim 380 mm of the edge",
        "     of the composite ring of that cell",
        "     (cell/data/machining_cell.toml), seed 002's roughing: a 10 mm cutter at",
        "     1720 mm/min, the program's 40 points from CAM, a 2 s pause to synchronise the",
        "     CMM's measurement on. Run it on that cell; cell correct rewrites the path",
        "     from the run (docs/mirror-correction.md). Generated by",
        "     cell.bench.mirror.contour_task_xml. -->",
        '<tasks xmlns="urn:cell:tasks:1" version="1" name="ring edge trim"',
        '       length-unit="mm" angle-unit="rad">',
        "  <references>",
        '    <location id="calibration-centre">',
        pose(centre, "      "),
        "    </location>",
        '    <location id="above-start">',
        pose(above @ points[0], "      "),
        "    </location>",
        '    <location id="above-end">',
        pose(above @ points[-1], "      "),
        "    </location>",
        "  </references>",
        "  <sequence>",
        '    <calibrate id="calibrate" around="calibration-centre" mount="c2" poses="20"',
        '               spread="100" tilt="0.2"/>',
        '    <move id="to-start" to="above-start" point="tcp" speed="100"/>',
        f'    <polyline id="contour" point="tcp" speed="{FEED_MPS * 1e3:.4f}" '
        f'pause="{PAUSE_S:g}" spindle="true"',
        f'              cut-from="{program.cut[0] + 1}" cut-to="{program.cut[1] + 1}">',
        *(f"      <waypoint>{pose(p, '')}</waypoint>" for p in points),
        "    </polyline>",
        '    <move id="retract" to="above-end" point="tcp" speed="50"/>',
        "  </sequence>",
        "</tasks>",
        "",
    ]
    return "\n".join(lines)


@dataclass(frozen=True)
class Chain:
    """What the in-process controller believes: where the base is, the tool, the target."""

    T_world_base: Pose
    T_flange_tcp: Pose  # the tool data the robot is commanded with (nominal)
    T_reflector_tcp: Pose  # the CMM's calibrated target-to-tip relation


@dataclass
class MachiningRun:
    """One pass: the CMM's samples of the tip, the truth, and the machined edge."""

    program: Program
    t_s: NDArray[np.float64]
    measured_m: NDArray[np.float64]
    measured_R: NDArray[np.float64]
    truth_t_s: NDArray[np.float64]
    truth_m: NDArray[np.float64]
    edge_error_m: NDArray[np.float64]
    """The machined edge's radius error over the machining part (m; > 0: material left)."""
    force_N: NDArray[np.float64]
    sigma_rad: float = 0.0

    def true_error(self, target: Program) -> NDArray[np.float64]:
        """The true tip against ``target`` over the machining part, on the time base the
        pause gave the measurement (seed table 2's error, seen by a noise-free C-track)."""
        sync = by_pause(self.t_s, self.measured_m, self.program)
        return deviation(self.truth_t_s, self.truth_m, self.program, sync.t0_s, target).position_m


def _world(cell: CellDescription, noise_seed: int) -> SimWorld:
    """A fresh cell (a fresh copy of the part); the CMM keeps its session's bias and draws
    new noise."""
    world = SimWorld.from_cell(cell)
    spec = tracker_spec(cell.tracker.model)
    world.tracker = SimTracker(spec, cell.sim.seed, noise_seed=noise_seed)
    return world


def _robot(world: SimWorld) -> SimRobot:
    robot = world.robot
    assert isinstance(robot, SimRobot)  # what SimWorld.from_cell builds
    return robot


def _command(chain: Chain, T_world_tcp: Pose) -> Pose:
    return chain.T_world_base.inv() @ T_world_tcp @ chain.T_flange_tcp.inv()


def _settle(world: SimWorld, timeout_s: float = 30.0) -> None:
    if not world.run_until(lambda w: not w.robot.moving and w.robot.settled, timeout_s):
        raise RuntimeError("the simulated robot did not settle")


def reference(cell: CellDescription, chain: Chain, seed: int) -> Pose:
    """T_world_base as the seed's cell is referenced: the CMM's tip at rest at poses about the
    path (its points, 30 mm up and down) fitted rigidly to where the robot puts it."""
    world = _world(cell, seed)
    robot = _robot(world)
    tips_world, tips_base = [], []
    for point in contour_points(cell)[::6]:
        for dz in (-0.03, 0.0, 0.03):
            target = Pose.from_translation([0.0, 0.0, dz]) @ point
            robot.move_l(_command(chain, target), 0.1)
            _settle(world)
            world.step(0.3)
            world.take_readings()
            world.step(1.0)
            ok = [r.pose for r in world.take_readings() if r.ok and r.pose is not None]
            tips_world.append(np.mean([(p @ chain.T_reflector_tcp).position for p in ok], axis=0))
            tips_base.append((robot.reported_flange_pose() @ chain.T_flange_tcp).position)
    return Pose.from_matrix(kabsch(np.array(tips_base), np.array(tips_world)))


def run_program(
    cell: CellDescription, chain: Chain, program: Program, noise_seed: int
) -> MachiningRun:
    """Machine ``program`` on a fresh copy of the part: approach, pause, the path, measured."""
    world = _world(cell, noise_seed)
    robot, end_effector = _robot(world), world.end_effector
    assert end_effector.machining is not None
    poses = _poses(program)
    robot.move_l(_command(chain, poses[0]), 0.1)
    _settle(world)
    world.plc.request_outputs({"spindle_on": True})
    world.step(SPINUP_S)
    world.take_readings()
    truth_t: list[float] = []
    truth_p: list[NDArray[np.float64]] = []
    forces: list[float] = []
    readings: list[TrackerReading] = []

    def tick() -> None:
        world.step(TICK_S)
        truth_t.append(world.t_s)
        truth_p.append(end_effector.T_world_tcp()[:3, 3].copy())
        forces.append(float(np.linalg.norm(machining.last.force_N)))
        readings.extend(world.take_readings())

    machining = end_effector.machining
    for _ in range(round(PAUSE_S / TICK_S)):  # seed 3.3.1: the pause to synchronise on
        tick()
    path = ToolPath.polyline([p.matrix for p in poses], PATH_ZONE_M)  # the TCP in world
    robot.move_path(
        path.transformed(chain.T_world_base.inv().matrix),
        program.speed_mps,
        chain.T_flange_tcp.matrix,
        accel_mps2=PATH_ACCEL_MPS2,
    )
    while robot.moving or not robot.settled:
        tick()
    for _ in range(round(0.5 / TICK_S)):
        tick()
    world.plc.request_outputs({"spindle_on": False})
    ok = [r for r in readings if r.ok and r.pose is not None]
    measured = [r.pose @ chain.T_reflector_tcp for r in ok]  # type: ignore[operator]
    angles, edge = machining.part.shape_error_m()
    first, last = program.cut if program.cut is not None else (0, program.n_points - 1)
    cut_angles = [machining.part.angle_of(program.positions_m[k, :2]) for k in (first, last)]
    edge = edge[(angles >= min(cut_angles)) & (angles <= max(cut_angles))]
    return MachiningRun(
        program,
        np.array([r.t_s for r in ok]),
        np.array([m.position for m in measured]),
        np.array([m.rotation_matrix for m in measured]),
        np.array(truth_t),
        np.array(truth_p),
        edge,
        np.array(forces),
        sigma_rad=world.tracker.spec.orientation_sigma_rad * math.sqrt(0.8),
    )


def _poses(program: Program) -> list[Pose]:
    assert program.rotations is not None
    return [
        Pose.from_matrix(np.vstack([np.column_stack([R, p]), [0.0, 0.0, 0.0, 1.0]]))
        for p, R in zip(program.positions_m, program.rotations, strict=True)
    ]


@dataclass
class Correction:
    """The seed's processing of one run: sync, error, smoothing."""

    sync_t0_s: float
    sync_residual_m: float
    correlation_offset_s: float
    error: SmoothedError


def process(
    run: MachiningRun, target: Program, method: str, sigma_m: float, orientation: bool = False
) -> Correction:
    """Sync by the pause, the error against ``target``, smoothed (``zones`` or ``raw``);
    ``orientation`` takes the measured rotation too (the seed's six coordinates)."""
    sync = by_pause(run.t_s, run.measured_m, run.program)
    correlated = by_correlation(run.t_s, run.measured_m, run.program, sync.t0_s, 0.5)
    rotations = run.measured_R if orientation else None
    dev = deviation(run.t_s, run.measured_m, run.program, sync.t0_s, target, rotations=rotations)
    error = smooth(dev, sigma_m, run.sigma_rad, method=method)  # type: ignore[arg-type]
    return Correction(sync.t0_s, sync.residual_m, correlated.t0_s - sync.t0_s, error)


@dataclass
class PartResult:
    """The figures of one part, per method."""

    errors: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    edges: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    zones: list[int] = field(default_factory=list)
    zone_rms_m: list[float] = field(default_factory=list)
    zone_met: list[bool] = field(default_factory=list)
    correlation_offsets_s: list[float] = field(default_factory=list)
    forces_N: dict[str, float] = field(default_factory=dict)
    response: NDArray[np.float64] | None = None


METHODS = (
    ("raw", "raw path"),
    ("naive", "naive mirror (no smoothing)"),
    ("zones", "seed: zone regression"),
    ("six", "seed: zone regression, 6 coordinates"),
    ("second", "seed: second pass"),
    ("identified", "second pass, response identified"),
    ("prior", "one pass, response of the previous part"),
)


class _Runner:
    """Runs programs on fresh copies of one part and keeps their true figures."""

    def __init__(self, cell: CellDescription, chain: Chain, part: int, result: PartResult):
        self.cell = _with_part_seed(cell, part)
        self.chain = chain
        self.program = contour_program(self.cell)
        self.result = result
        self._noise = iter(range(1000 * (part + 1), 1000 * (part + 2)))

    def __call__(self, name: str, program: Program) -> MachiningRun:
        machined = run_program(self.cell, self.chain, program, next(self._noise))
        result = self.result
        result.errors[name] = machined.true_error(self.program)
        result.edges[name] = machined.edge_error_m
        active = machined.force_N[machined.force_N > 1.0]
        result.forces_N[name] = float(active.mean()) if len(active) else 0.0
        return machined


def bench_part(
    cell: CellDescription, chain: Chain, part: int, sigma_m: float = CTRACK_SIGMA_M
) -> tuple[PartResult, MachiningRun]:
    """The six runs of one part (seed ``part`` of the stock), their true figures; and its
    raw run, for `prior_pass`."""
    result = PartResult()
    run = _Runner(cell, chain, part, result)
    program = run.program
    raw = run("raw", program)
    naive = process(raw, program, "raw", sigma_m)
    run("naive", mirror(program, naive.error))
    first = process(raw, program, "zones", sigma_m)
    _note(result, first)
    run("six", mirror(program, process(raw, program, "zones", sigma_m, orientation=True).error))
    corrected = mirror(program, first.error)
    second_run = run("zones", corrected)
    second = process(second_run, program, "zones", sigma_m)
    _note(result, second)
    run("second", mirror(corrected, second.error))
    frames = path_frames(program)
    cut = program.cut_points
    offsets = (corrected.positions_m - program.positions_m)[cut]
    d1 = first.error(program.point_times_s)[cut, :3]
    d2 = second.error(corrected.point_times_s)[cut, :3]
    response = identify_response(offsets, d1, d2, frames[cut])
    result.response = response
    run("identified", newton(corrected, program, second.error, response, frames))
    return result, raw


def prior_pass(
    cell: CellDescription,
    chain: Chain,
    part: int,
    result: PartResult,
    raw: MachiningRun,
    response: NDArray[np.float64],
    sigma_m: float = CTRACK_SIGMA_M,
) -> None:
    """One pass from the raw run with the response identified on another part: u = −M⁻¹·Ê."""
    run = _Runner(cell, chain, part, result)
    program = run.program
    first = process(raw, program, "zones", sigma_m)
    run("prior", newton(program, program, first.error, response, path_frames(program)))


def _note(result: PartResult, correction: Correction) -> None:
    zones = correction.error.zones[:3]
    result.zones.extend(z.n_zones for z in zones)
    result.zone_rms_m.extend(z.rms for z in zones)
    result.zone_met.extend(z.met for z in zones)
    result.correlation_offsets_s.append(correction.correlation_offset_s)


def _with_part_seed(cell: CellDescription, part: int) -> CellDescription:
    machining = dict(cell.sim.machining)
    machining["part"] = {**machining.get("part", {}), "seed": part}
    return cell.model_copy(update={"sim": cell.sim.model_copy(update={"machining": machining})})


def nominal_chain(cell: CellDescription, seed: int = 0) -> Chain:
    """The tool data from the cell description; the CMM's target-to-tip calibrated to
    ``CHAIN_SIGMA_M``; T_world_base nominal (until `reference`)."""
    from devices.sim.truth import resolve_truth

    assert cell.spindle is not None
    assert cell.spindle.tcp is not None
    mounts = cell.robot.mounts
    assert cell.robot.chuck_capto is not None
    assert cell.robot.base is not None
    T_flange_tcp = (
        mounts["chuck"].to_pose() @ cell.robot.chuck_capto.to_pose() @ cell.spindle.tcp.to_pose()
    )
    truth = resolve_truth(cell)
    assert truth.T_capto_tcp is not None
    true_reflector_tcp = (
        (truth.T_flange_mount["c2"] @ truth.T_capto_reflector).inv()
        @ truth.T_flange_mount["chuck"]
        @ truth.T_chuck_capto
        @ truth.T_capto_tcp
    )
    error = np.random.default_rng(seed).normal(0.0, CHAIN_SIGMA_M, 3)
    calibrated = Pose.from_translation(error) @ true_reflector_tcp  # error in the target frame
    return Chain(cell.robot.base.to_pose(), T_flange_tcp, calibrated)


def compliance(
    cell: CellDescription, chain: Chain, force_N: float = 101.0
) -> dict[str, list[float]]:
    """The tip's deflection (m, per world axis) under ``force_N`` along x, y and z at the middle
    of the path, for the IRB4400's stiffness and for this cell's (seed 4: 101 N in the plane)."""
    from devices.sim.robot_errors import RobotErrorParams

    middle = contour_points(cell)[N_POINTS // 2]
    results = {}
    for name, stiffness in (
        ("IRB4400", RobotErrorParams().stiffness_Nm_per_rad),
        (cell.id, cell.sim.robot.get("stiffness_Nm_per_rad")),
    ):
        robot_cell = cell
        if stiffness is not None:
            robot = {**cell.sim.robot, "stiffness_Nm_per_rad": list(stiffness)}
            sim = cell.sim.model_copy(update={"robot": robot, "machining": {}})
            robot_cell = cell.model_copy(update={"sim": sim})
        world = _world(robot_cell, 0)
        _robot(world).move_l(_command(chain, middle), 0.1)
        _settle(world)
        tip = world.end_effector.T_world_tcp()[:3, 3]
        R_base_world = world.truth.T_world_base.rotation_matrix.T
        deflections = []
        for axis in range(3):
            force = np.zeros(3)
            force[axis] = force_N
            lever = tip - world.end_effector.T_world_flange[:3, 3]
            world.robot.set_external_wrench(
                R_base_world @ force, R_base_world @ np.cross(lever, force)
            )
            world.robot.step(0.2)
            world.end_effector.update_flange()
            loaded = world.end_effector.T_world_tcp()[:3, 3]
            deflections.append(float(np.linalg.norm(loaded - tip)))
            world.robot.set_external_wrench(np.zeros(3), np.zeros(3))
            world.robot.step(0.2)
        results[name] = deflections
    return results


def main(parts: int = 10, cell_file: Path | None = None, console: Console | None = None) -> None:
    """Run the benchmark and print its table."""
    console = console or terminal_console()
    cell = load_cell(cell_file or CELL_FILE)
    chain = nominal_chain(cell)
    chain = Chain(reference(cell, chain, seed=1), chain.T_flange_tcp, chain.T_reflector_tcp)
    results, raws = [], []
    for part in range(parts):
        result, raw = bench_part(cell, chain, part)
        results.append(result)
        raws.append(raw)
        console.print(f"part {part + 1}/{parts}: six runs done", style="dim")
    for part, (result, raw) in enumerate(zip(results, raws, strict=True)):
        previous = results[part - 1].response  # part 0 takes the last part's
        assert previous is not None
        prior_pass(cell, chain, part, result, raw, previous)
    _print(console, results, cell)
    for name, deflections in compliance(cell, chain).items():
        console.print(
            f"robot stiffness {name}: the tip moves "
            + " / ".join(f"{d * 1e3:.3f}" for d in deflections)
            + " mm under 101 N along world x / y / z at the middle of the path"
        )


def _print(console: Console, results: list[PartResult], cell: CellDescription) -> None:
    def mm(x: float) -> str:
        return f"{x * 1e3:.3f}"

    def pct(values: list[float]) -> str:
        mean = 100 * statistics.fmean(values)
        spread = 100 * statistics.pstdev(values) if len(values) > 1 else 0.0
        return f"{mean:.1f} ± {spread:.1f}"

    summary = Table(
        title=f"Off-line mirror correction: {len(results)} parts, C-track σ = "
        f"{CTRACK_SIGMA_M * 1e3:g} mm, true tool tip over the machining part "
        "(seed 002: 87 ± 5 % removed)"
    )
    for header in (
        "run",
        "‖mean‖ mm",
        "‖RMS‖ mm",
        "removed, ‖mean‖ %",
        "removed, ‖RMS‖ %",
        "edge RMS mm",
        "force N",
    ):
        summary.add_column(header, justify="left" if header == "run" else "right")
    axes = Table(title="per axis, mean over the parts (seed table 2: mean error and RMS)")
    for header in ("run", "mean x", "mean y", "mean z", "RMS x", "RMS y", "RMS z"):
        axes.add_column(header + ("" if header == "run" else " mm"), justify="right")
    raw_stats = [error_stats(r.errors["raw"]) for r in results]
    for key, label in METHODS:
        stats = [error_stats(r.errors[key]) for r in results]
        shares = [share_removed(b, a) for b, a in zip(raw_stats, stats, strict=True)]
        edge = math.sqrt(statistics.fmean(float(np.mean(r.edges[key] ** 2)) for r in results))
        summary.add_row(
            label,
            mm(statistics.fmean(s.mean_norm_m for s in stats)),
            mm(statistics.fmean(s.rms_norm_m for s in stats)),
            "—" if key == "raw" else pct([s[0] for s in shares]),
            "—" if key == "raw" else pct([s[1] for s in shares]),
            mm(edge),
            f"{statistics.fmean(r.forces_N[key] for r in results):.1f}",
        )
        mean = np.mean([s.mean_m for s in stats], axis=0)
        rms = np.sqrt(np.mean([s.rms_m**2 for s in stats], axis=0))
        axes.add_row(label, *(mm(v) for v in mean), *(mm(v) for v in rms))
    console.print(summary)
    console.print(axes)
    passes = [("raw", "zones"), ("zones", "second"), ("zones", "identified")]
    gains = []
    for before, after in passes:
        gain = [
            share_removed(error_stats(r.errors[before]), error_stats(r.errors[after]))[0]
            for r in results
        ]
        gains.append(f"{after} on {before} {pct(gain)} %")
    console.print("gain of each pass (‖mean‖, on what the pass before left): " + "; ".join(gains))
    zones = [z for r in results for z in r.zones]
    rms = [x for r in results for x in r.zone_rms_m]
    met = sum(m for r in results for m in r.zone_met)
    offsets = [abs(o) for r in results for o in r.correlation_offsets_s]
    console.print(
        f"zone regression (x, y, z of the first and second correction of each part): "
        f"{min(zones)}-{max(zones)} zones, RMS {mm(min(rms))}-{mm(max(rms))} mm, "
        f"RMS ≈ σ ± 0.01 mm met in {met} of {len(zones)}"
    )
    console.print(
        f"sync by correlation against the pause: |Δt0| mean "
        f"{1e3 * statistics.fmean(offsets):.1f} ms, max {1e3 * max(offsets):.1f} ms "
        f"({FEED_MPS * max(offsets) * 1e3:.3f} mm along the path at the feed)"
    )
    M = np.mean([r.response for r in results if r.response is not None], axis=0)
    console.print(
        "identified response M (tangent, normal, tool axis; the seed assumes I): "
        + "; ".join(" ".join(f"{v:+.3f}" for v in row) for row in M)
    )
    console.print(
        f"cell {cell.id!r}; the real-time loop combined with this correction was not run: "
        "the polyline task does not arm the 4 ms path loop (docs/realtime.md)"
    )
