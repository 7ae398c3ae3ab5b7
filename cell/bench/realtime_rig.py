"""An in-process cell for the real-time loop, stepped in simulated time.

The simulated robot of the cell description (`devices.sim.world.robot_at`), its true mounts
(`devices.sim.truth`), the cell's tracker model measuring one target at a time (the SMR on
its nest, an SMR in the tool cup or in the ballbar's pivot cup), and the pure law stepped
every 4 ms tick as the robot agent's runner steps it over the bus (`devices.robot.realtime`).
Tracker samples reach the law after the tracker's latency, stamped with its clock's jitter
(`devices.sim.tracker.TrackerSpec.latency_s`): seed 5.2's two clocks.

`calibrate` runs the seed's own calibrations (sec. 3-5) on it: the SMR offset from A5/A6
sweeps (eqs. 1-7), the tool ball in the same flange frame, and T_world_base as the
least-squares fit of the SMR's tracker positions to the robot's estimates around the work.
The benchmarks then judge the loop by the truth (`devices.sim.ballbar`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cell.calibration import fit_rigid, smr_offset_from_wrist_circles
from cell.celldesc import CellDescription
from cell.geometry import Pose
from cell.kinematics import KinematicsError
from cell.path import ToolPath
from cell.realtime import Cycle, CycleOutput, Measurement, PathCompensation, RealtimeConfig
from cell.reversal import FeedForward
from cell.se3 import invert_transform
from devices.robot.realtime import PathPlan
from devices.sim.robot import SimRobot
from devices.sim.seeding import rng_for
from devices.sim.tracker import SimTracker, tracker_spec
from devices.sim.truth import resolve_truth
from devices.sim.world import robot_at

__all__ = ["SPINDLE_MASS_KG", "Calibration", "PathRun", "RealtimeRig"]

TICK_S = 0.004
SPINDLE_MASS_KG = 12.0
"""The seed's spindle end effector (1 kW, ER20): mass assumed; centre 0.1 m out."""
SWEEP_DEG = 20.0
"""A5/A6 sweep half-range: the SMR must stay within the ION's ±30° acceptance."""


@dataclass(frozen=True)
class Calibration:
    """What the seed's calibrations found: T_world_base, the SMR and the tool ball on the
    flange (in the frame the A5/A6 sweeps reconstruct)."""

    T_world_base: NDArray[np.float64]
    p_flange_smr: NDArray[np.float64]
    p_flange_ball: NDArray[np.float64]
    fit_rms_m: float
    R_flange_smr: NDArray[np.float64] | None = None
    """A 6DOF reflector's orientation on the flange (None for an SMR)."""

    @property
    def T_base_world(self) -> NDArray[np.float64]:
        return invert_transform(self.T_world_base)

    def T_flange_smr(self) -> NDArray[np.float64]:
        T = np.eye(4)
        if self.R_flange_smr is not None:
            T[:3, :3] = self.R_flange_smr
        T[:3, 3] = self.p_flange_smr
        return T

    def T_flange_ball(self, rotation: NDArray[np.float64]) -> NDArray[np.float64]:
        T = np.eye(4)
        T[:3, :3] = rotation
        T[:3, 3] = self.p_flange_ball
        return T


@dataclass
class PathRun:
    """One path under the loop (or without it): what each tick recorded."""

    t_s: list[float] = field(default_factory=list)
    s_m: list[float] = field(default_factory=list)
    ball_m: list[NDArray[np.float64]] = field(default_factory=list)
    outputs: list[CycleOutput] = field(default_factory=list)
    duration_s: float = 0.0


class RealtimeRig:
    """The robot, the tracker and the targets on the robot, in simulated time."""

    def __init__(self, cell: CellDescription, ball_offset_m: float = 0.10) -> None:
        self.cell = cell
        truth = resolve_truth(cell)
        self.T_world_base = truth.T_world_base.matrix
        self.robot: SimRobot = robot_at(cell)
        self.robot.set_payload(SPINDLE_MASS_KG, (0.0, 0.0, 0.10))
        self.spec = tracker_spec(cell.tracker.model)
        self.tracker = SimTracker(self.spec, cell.sim.seed)
        self._stamp_rng = rng_for(cell.sim.seed, "tracker", "stamps")
        ball = np.eye(4)
        ball[2, 3] = -ball_offset_m  # out of the tool along the capto's −z
        chuck = truth.T_flange_mount["chuck"].matrix @ truth.T_chuck_capto.matrix
        self.targets = {
            "smr": truth.T_flange_mount["c2"].matrix @ truth.T_capto_reflector.matrix,
            "ball": chuck @ ball,
        }
        """True T_flange_<target>: the SMR on its nest, the ball (and an SMR in its cup)."""
        self.nominal_ball = (
            cell.robot.mounts["chuck"].to_pose().matrix
            @ cell.robot.chuck_capto.to_pose().matrix  # type: ignore[union-attr]
            @ ball
        )
        self.target = "smr"
        self.refused = 0
        """Corrections the simulated controller refused (a step beyond 1 mm / 2 mrad)."""
        self._fixed: NDArray[np.float64] | None = None  # an SMR in a fixed cup (world)
        self._next_sample = 0
        self._queue: deque[tuple[float, Measurement]] = deque()
        self._previous: NDArray[np.float64] | None = None

    # -- truth ---------------------------------------------------------------------------------
    def true_target(self, name: str | None = None) -> NDArray[np.float64]:
        """T_world_<target> now: the SMR (or its cup) on the robot, by truth."""
        T = (
            self.T_world_base
            @ self.robot.true_flange_pose().matrix
            @ self.targets[name or self.target]
        )
        return T

    def true_ball(self) -> NDArray[np.float64]:
        return self.true_target("ball")[:3, 3]

    # -- the tracker ----------------------------------------------------------------------------
    def select(self, target: str | None, fixed_m: NDArray[np.float64] | None = None) -> None:
        """Put the SMR on ``target`` (``smr``, ``ball``) or in a fixed cup at ``fixed_m``; the
        beam breaks while it is carried and the tracker re-acquires it."""
        self.target = target or "smr"
        self._fixed = fixed_m
        self._previous = None
        self.tracker.break_beam()

    def _target_pose(self) -> NDArray[np.float64]:
        if self._fixed is None and self.target == "smr":
            return self.true_target()
        p = self._fixed if self._fixed is not None else self.true_target()[:3, 3]
        T = np.eye(4)
        T[:3, 3] = p
        z = -p / np.linalg.norm(p)  # an SMR in a cup is turned to face the tracker
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        return T

    def step(self) -> list[Measurement]:
        """One 4 ms tick; the tracker samples that have reached the controller since."""
        previous = self._previous if self._previous is not None else self._target_pose()
        self.robot.step(TICK_S)
        t = self.robot.time_s
        current = self._target_pose()
        self._previous = current
        rate = self.spec.sample_rate_hz
        velocity = (current[:3, 3] - previous[:3, 3]) / TICK_S
        while self._next_sample / rate <= t + 1e-12:
            t_sample = self._next_sample / rate
            self._next_sample += 1
            f = min(max(1.0 - (t - t_sample) / TICK_S, 0.0), 1.0)
            T = current.copy()
            T[:3, 3] = previous[:3, 3] + f * (current[:3, 3] - previous[:3, 3])
            reading = self.tracker.sample(t_sample, Pose.from_matrix_unchecked(T), velocity)
            if reading.ok and reading.position_m is not None:
                stamp = t_sample + self.spec.stamp_jitter_s * float(
                    self._stamp_rng.standard_normal()
                )
                rotation = reading.pose.rotation_matrix if reading.pose is not None else None
                self._queue.append(
                    (
                        t_sample + self.spec.latency_s,
                        Measurement(stamp, reading.position_m, rotation),
                    )
                )
        due = []
        while self._queue and self._queue[0][0] <= t:
            due.append(self._queue.popleft()[1])
        return due

    def settle(self, law: PathCompensation | None = None, limit_s: float = 30.0) -> None:
        """Until the motion has ended and the robot has settled; with the loop running, its
        corrections keep the servo busy, so the motion's end and 0.3 s more."""
        end = self.robot.time_s + limit_s
        while self.robot.moving and self.robot.time_s < end:
            self.tick(law)
        if law is not None:
            self.wait(0.3, law)
            return
        while not self.robot.settled and self.robot.time_s < end:
            self.tick(law)

    def wait(self, seconds: float, law: PathCompensation | None = None) -> None:
        for _ in range(round(seconds / TICK_S)):
            self.tick(law)

    def measure(self, seconds: float) -> NDArray[np.float64]:
        """The mean of the tracker's positions over ``seconds`` (world)."""
        return self.measure_pose(seconds)[0]

    def measure_pose(
        self, seconds: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The mean position over ``seconds`` (world) and, from a 6DOF tracker, the mean
        rotation (chordal L2 mean, thesis 3.2.5). A tracker that measured nothing in that
        time (re-acquiring after the target was out of view) gets its re-acquisition time,
        then the window again."""
        points, rotations = [], []

        def collect(ticks: int, until_first: bool = False) -> None:
            for _ in range(ticks):
                for m in self.step():
                    points.append(m.position_m)
                    if m.rotation is not None:
                        rotations.append(m.rotation)
                if until_first and points:
                    return

        window = round(seconds / TICK_S)
        collect(window)
        if not points:
            collect(round((self.spec.reacquire_s + 0.5) / TICK_S), until_first=True)
            if points:
                points.clear()
                rotations.clear()
                collect(window)
        if not points:
            raise RuntimeError(f"the tracker measured nothing of {self.target} for {seconds} s")
        rotation = None
        if rotations:
            u, _, vt = np.linalg.svd(np.sum(rotations, axis=0))
            rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        return np.mean(points, axis=0), rotation

    # -- the loop -----------------------------------------------------------------------------
    def tick(
        self,
        law: PathCompensation | None,
        feed_forward: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> CycleOutput | None:
        """One tick with the loop closed (or open with ``law`` None)."""
        measurements = self.step()
        if law is None:
            return None
        for m in measurements:
            law.observe(m)
        robot = self.robot
        ff_m, ff_rad = feed_forward if feed_forward is not None else (None, None)
        out = law.step(
            Cycle(
                robot.time_s,
                robot.planned_flange_matrix(),
                feed_forward_m=ff_m,
                feed_forward_rad=ff_rad,
            )
        )
        try:
            robot.set_realtime_correction(out.translation_m, out.rotation_rad)
        except ValueError:
            self.refused += 1  # beyond the controller's per-cycle limit: held, as a driver does
        robot.set_override(max(out.override, 1e-3))
        return out

    def law(self, config: RealtimeConfig, calibration: Calibration) -> PathCompensation:
        return PathCompensation(config, calibration.T_base_world, calibration.T_flange_smr())

    def run_path(
        self,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        speed_mps: float,
        law: PathCompensation | None = None,
        plan: PathPlan | None = None,
        on_tick: Callable[[PathRun], None] | None = None,
    ) -> PathRun:
        """Follow ``path`` (base) to its end; the ball's truth and the loop's output per tick."""
        robot = self.robot
        robot.move_path(path, speed_mps, T_flange_tcp)
        run = PathRun()
        start = robot.time_s
        ff: FeedForward | None = plan.feed_forward if plan is not None else None
        while robot.moving:
            s = plan.locate(robot.planned_flange_matrix()) if plan is not None else math.nan
            out = self.tick(law, ff.update(s, robot.setpoint_rad) if ff is not None else None)
            run.t_s.append(robot.time_s - start)
            run.s_m.append(s)
            run.ball_m.append(self.true_ball())
            if out is not None:
                run.outputs.append(out)
            if on_tick is not None:
                on_tick(run)
        run.duration_s = robot.time_s - start
        return run

    # -- the seed's calibrations (sec. 3-5) ------------------------------------------------------
    def calibrate(self, work: NDArray[np.float64], spread_m: float = 0.5) -> Calibration:
        """The SMR offset from A5/A6 sweeps (±20°) at the flange pose ``work`` (base, 4×4),
        T_world_base from 16 poses within ``spread_m`` of it (its orientation kept), and the
        tool ball relative to the SMR at ``work``."""
        robot = self.robot
        robot.move_j(Pose.from_matrix(work), 0.3)
        self.settle()
        q0 = robot.setpoint_rad.copy()
        self.select("smr")
        self.wait(1.2)  # the ION re-acquires
        p0 = self.measure(0.5)

        def sweep(axis: int) -> NDArray[np.float64]:
            points = []
            for angle in np.linspace(-SWEEP_DEG, SWEEP_DEG, 5):
                q = q0.copy()
                q[axis] += math.radians(float(angle))
                robot.move_j(q, 0.2)
                self.settle()
                self.wait(0.3)
                try:
                    points.append(self.measure(0.5))
                except RuntimeError:
                    continue  # the SMR turned out of the tracker's view: one point fewer
            if len(points) < 3:
                raise RuntimeError(f"the A{axis + 1} sweep kept fewer than 3 points in view")
            return np.array(points)

        a6, a5 = sweep(5), sweep(4)
        offset = smr_offset_from_wrist_circles(a6, a5, p0, robot.nominal.links[5].d)
        # Eqs. 1-7 give the flange as it would stand with A6 at 0°; P_0 here was taken with
        # A6 at q6 (the SMR must face the tracker), so the flange at P_0 is R·Rz(q6).
        F = offset.T_world_flange.matrix.copy()
        c, sn = math.cos(q0[5]), math.sin(q0[5])
        F[:3, :3] = F[:3, :3] @ np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
        p_smr = F[:3, :3].T @ (p0 - F[:3, 3])
        robot.move_j(q0, 0.2)
        self.settle()
        estimated, measured = [], []
        R = work[:3, :3]
        for k in range(8):
            angle = 2.0 * math.pi * k / 8
            for radius in (0.5 * spread_m, spread_m):
                T = work.copy()
                T[:3, 3] = work[:3, 3] + radius * (
                    math.cos(angle) * R[:, 0] + math.sin(angle) * R[:, 1]
                )
                try:
                    robot.move_j(Pose.from_matrix(T), 0.3)
                except KinematicsError:
                    continue  # beyond the reach: not part of the work
                self.settle()
                self.wait(0.3)
                measured.append(self.measure(0.5))
                F = robot.reported_flange_pose().matrix
                estimated.append(F[:3, :3] @ p_smr + F[:3, 3])
        fit = fit_rigid(np.array(estimated), np.array(measured))
        T_base_world = np.linalg.inv(fit.transform.matrix)
        # The tool ball against the SMR, at the work pose, in the frame the robot believes
        # it holds (an SMR in the tool's cup, then on its nest, twice, 2 s each): the robot's
        # orientation error there calibrates out with it, only its change along the path
        # remains (beyond the seed, whose vector bar used the A5/A6 sweeps again).
        robot.move_j(Pose.from_matrix(work), 0.2)
        self.settle()
        ball, smr = [], []
        R_smr = None
        for _ in range(2):
            self.select("ball")
            self.wait(1.2)
            ball.append(self.measure(2.0))
            self.select("smr")
            self.wait(1.2)
            position, R_smr = self.measure_pose(2.0)
            smr.append(position)
        R_plan = robot.planned_flange_matrix()[:3, :3]
        relative = R_plan.T @ T_base_world[:3, :3] @ (np.mean(ball, axis=0) - np.mean(smr, axis=0))
        R_flange_smr = None
        if R_smr is not None:  # a 6DOF reflector: its orientation, in the same belief frame
            R_flange_smr = R_plan.T @ T_base_world[:3, :3] @ R_smr
        return Calibration(fit.transform.matrix, p_smr, p_smr + relative, fit.rms_m, R_flange_smr)

    def measure_fixed(
        self, point_m: NDArray[np.float64], seconds: float = 1.0
    ) -> NDArray[np.float64]:
        """An SMR in a fixed cup at ``point_m`` (world), measured by the tracker."""
        self.select(None, point_m)
        self.wait(1.2)
        measured = self.measure(seconds)
        self.select("smr")
        self.wait(1.2)
        return measured
