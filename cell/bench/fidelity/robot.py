"""The thesis's robot experiments, run on the simulated IRB4400 (thesis 5.1.1, 1.1.1).

Each function drives a fresh `SimRobot` through the procedure the thesis used
and measures the true flange as the laser tracker did (TCP0 in robot base
coordinates). The fidelity tests and ``cell bench fidelity`` call them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.geometry import Pose, pose_error
from cell.kinematics import KinematicsError
from devices.sim.robot import SimRobot
from devices.sim.robot_errors import RobotErrorParams

__all__ = [
    "THESIS_TOOL_COM_M",
    "THESIS_TOOL_MASS_KG",
    "AbsoluteErrorResult",
    "BacklashResult",
    "ResolutionResult",
    "StraightLineResult",
    "absolute_error",
    "axis1_backlash",
    "detrend",
    "error_stats",
    "relative_resolution",
    "settle",
    "straight_line",
    "workspace_grid",
]

TOOL_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
"""Flange orientation of the experiments: tool z pointing down, flange x along base −x."""

THESIS_TOOL_MASS_KG = 10.0
THESIS_TOOL_COM_M = (0.0, 0.0, 0.1)
"""The chuck with the 6DOF reflector on the thesis robot's flange (mass assumed)."""


def settle(robot: SimRobot, limit_s: float = 60.0) -> None:
    """Step until the robot has finished its motion and settled."""
    end = robot.time_s + limit_s
    while robot.moving or not robot.settled:
        if robot.time_s > end:
            raise RuntimeError(f"robot did not settle within {limit_s} s: {robot.motion}")
        robot.step()


def detrend(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matlab ``detrend``: subtract the least-squares line through the samples (over index)."""
    index = np.arange(len(values), dtype=float)
    slope, intercept = np.polyfit(index, values, 1)
    return values - (slope * index + intercept)


def _robot(seed: int, params: RobotErrorParams | None) -> SimRobot:
    robot = SimRobot(params, seed=seed)
    robot.set_payload(THESIS_TOOL_MASS_KG, THESIS_TOOL_COM_M)
    return robot


@dataclass(frozen=True)
class StraightLineResult:
    """Thesis fig. 5.3: deviation of TCP0 from the ideal line, detrended."""

    y_m: NDArray[np.float64]
    x_dev_m: NDArray[np.float64]
    z_dev_m: NDArray[np.float64]
    z_variation_m: float
    x_step_m: float


def straight_line(seed: int = 0, params: RobotErrorParams | None = None) -> StraightLineResult:
    """MoveL (1000, 1000, 1600) mm → (1000, −1000, 1600) mm at 100 mm/s, tool down (5.1.1).

    The z variation is the peak-to-peak of detrended z. The x step is where
    axis 2 reverses (y ≈ 0): lines fitted to detrended x on 30-200 mm either
    side, compared at the reversal.
    """
    robot = _robot(seed, params)
    start = Pose.from_quat([1.0, 1.0, 1.6], TOOL_DOWN)
    robot.move_j(start, speed_fraction=0.3)
    settle(robot)
    robot.move_l(Pose.from_quat([1.0, -1.0, 1.6], TOOL_DOWN), speed_mps=0.1)
    samples = []
    reversal_y = None
    q2_rate_sign = 0.0
    previous_q2 = robot.setpoint_rad[1]
    while robot.moving:
        robot.step()
        samples.append(robot.true_flange_pose().position.copy())
        q2 = robot.setpoint_rad[1]
        rate = math.copysign(1.0, q2 - previous_q2) if q2 != previous_q2 else q2_rate_sign
        if q2_rate_sign and rate != q2_rate_sign and reversal_y is None:
            reversal_y = float(robot.reported_flange_pose().position[1])
        q2_rate_sign, previous_q2 = rate, q2
    p = np.array(samples)
    y, x_dev, z_dev = p[:, 1], detrend(p[:, 0]), detrend(p[:, 2])
    at = 0.0 if reversal_y is None else reversal_y
    before = (y > at + 0.03) & (y < at + 0.2)  # the line runs from +y to −y
    after = (y < at - 0.03) & (y > at - 0.2)
    x_before = np.polyval(np.polyfit(y[before], x_dev[before], 1), at)
    x_after = np.polyval(np.polyfit(y[after], x_dev[after], 1), at)
    return StraightLineResult(y, x_dev, z_dev, float(np.ptp(z_dev)), float(abs(x_after - x_before)))


@dataclass(frozen=True)
class BacklashResult:
    """Thesis fig. 5.5: measured minus reference angle of axis 1 after each step."""

    reference_rad: NDArray[np.float64]
    difference_rad: NDArray[np.float64]
    moved_positive: NDArray[np.bool_]
    backlash_rad: float


def axis1_backlash(seed: int = 0, params: RobotErrorParams | None = None) -> BacklashResult:
    """The program of fig. 5.4 on axis 1, measured through the true FK and the nominal inverse.

    Approach zero from the positive side; ten 0.01° steps up and ten back;
    then steps of 0.05° to 1.0° in 0.05° increments, back to zero after each.
    The measured angle is the nominal inverse (Robotics Toolbox ikine in the
    thesis) of the true flange pose. The backlash is the mean of the points
    reached moving negative minus the mean of those reached moving positive.
    """
    robot = _robot(seed, params)
    base = np.radians([0.0, 10.0, 10.0, 0.0, 45.0, 0.0])
    deg = math.pi / 180.0
    program = [0.5 * deg, 0.0]
    program += [0.01 * deg * k for k in range(1, 11)] + [0.01 * deg * k for k in range(9, -1, -1)]
    for k in range(1, 21):
        program += [0.05 * deg * k, 0.0]
    references, differences, positive = [], [], []
    previous = 0.0
    for q1 in program:
        target = base.copy()
        target[0] = q1
        robot.move_j(target, speed_fraction=0.05)
        settle(robot)
        measured = robot.nominal.inverse(robot.true_flange_pose(), near=target)
        references.append(q1)
        differences.append(measured[0] - q1)
        positive.append(q1 > previous)
        previous = q1
    diff = np.array(differences[1:])  # the first point only sets the approach direction
    up = np.array(positive[1:])
    return BacklashResult(
        np.array(references[1:]),
        diff,
        up,
        float(diff[~up].mean() - diff[up].mean()),
    )


@dataclass(frozen=True)
class ResolutionResult:
    """Thesis 5.1.1: small moves in one direction are realised in steps of about 5 µm."""

    commanded_step_m: float
    positions_m: NDArray[np.float64]
    jumps_m: NDArray[np.float64]
    step_m: float
    total_commanded_m: float
    total_realised_m: float


def relative_resolution(
    seed: int = 0, params: RobotErrorParams | None = None, steps: int = 60
) -> ResolutionResult:
    """MoveL steps of 1 µm along base x after a 5 mm approach in the same direction.

    The realised motion is the true flange position after each settled step;
    the resolution is the median size of the jumps the flange makes.
    """
    robot = _robot(seed, params)
    start = np.array([1.2, 0.2, 1.2])
    approach = start - np.array([0.005, 0.0, 0.0])
    robot.move_j(Pose.from_quat(approach, TOOL_DOWN), speed_fraction=0.3)
    settle(robot)
    robot.move_l(Pose.from_quat(start, TOOL_DOWN), speed_mps=0.01)
    settle(robot)
    step = 1e-6
    positions = [robot.true_flange_pose().position.copy()]
    for k in range(1, steps + 1):
        offset = np.array([k * step, 0.0, 0.0])
        robot.move_l(Pose.from_quat(start + offset, TOOL_DOWN), speed_mps=0.001)
        settle(robot)
        positions.append(robot.true_flange_pose().position.copy())
    p = np.array(positions)
    moves = np.linalg.norm(np.diff(p, axis=0), axis=1)
    jumps = moves[moves > 0.5e-6]
    return ResolutionResult(
        step,
        p,
        jumps,
        float(np.median(jumps)) if len(jumps) else 0.0,
        steps * step,
        float(p[-1, 0] - p[0, 0]),
    )


@dataclass(frozen=True)
class AbsoluteErrorResult:
    """Uncompensated absolute error over the workspace: reported versus true flange position.

    ``raw`` is in the robot's own base frame. ``calibrated`` is after the
    best-fit rigid transform between the two point sets, which is what remains
    once the cell has calibrated T_world_base from these poses (thesis 6.1):
    a constant part of the sag is a base-frame error and calibrates away.
    """

    targets: list[Pose]
    reported_m: NDArray[np.float64]
    true_m: NDArray[np.float64]
    rotation_errors_rad: NDArray[np.float64]

    @property
    def raw_errors_m(self) -> NDArray[np.float64]:
        return np.asarray(np.linalg.norm(self.reported_m - self.true_m, axis=1))

    @property
    def calibrated_errors_m(self) -> NDArray[np.float64]:
        centre_reported, centre_true = self.reported_m.mean(axis=0), self.true_m.mean(axis=0)
        rotation, _ = Rotation.align_vectors(
            self.true_m - centre_true, self.reported_m - centre_reported
        )  # Kabsch: the rotation taking reported to true
        fitted = rotation.apply(self.reported_m - centre_reported) + centre_true
        return np.asarray(np.linalg.norm(fitted - self.true_m, axis=1))


def error_stats(errors_m: NDArray[np.float64]) -> dict[str, float]:
    """Max, RMS and 95th percentile of a set of position errors (m)."""
    return {
        "max_m": float(errors_m.max()),
        "rms_m": float(np.sqrt(np.mean(errors_m**2))),
        "p95_m": float(np.percentile(errors_m, 95)),
    }


def workspace_grid() -> list[Pose]:
    """The cell's working volume in front of the robot: 27 positions 0.8-1.4 m out, each with
    the tool pointing down and tilted ±30° about base y (81 poses, the reachable ones used)."""
    down = Pose.from_quat([0, 0, 0], TOOL_DOWN)
    orientations = [
        Pose.from_rotvec([0, 0, 0], [0.0, tilt, 0.0]) @ down
        for tilt in (0.0, math.radians(30), math.radians(-30))
    ]
    return [
        Pose.from_quat([x, y, z], orientation.quat)
        for x in (0.8, 1.1, 1.4)
        for y in (-0.5, 0.0, 0.5)
        for z in (0.8, 1.2, 1.6)
        for orientation in orientations
    ]


def absolute_error(seed: int = 0, params: RobotErrorParams | None = None) -> AbsoluteErrorResult:
    """MoveJ to each grid pose; compare where the robot says it is with where it is."""
    robot = _robot(seed, params)
    targets, reported, true, rotation = [], [], [], []
    for target in workspace_grid():
        try:
            robot.move_j(target, speed_fraction=0.5)
        except KinematicsError:
            continue  # out of reach or beyond a joint limit: not part of the workspace
        settle(robot)
        R, L = robot.reported_flange_pose(), robot.true_flange_pose()
        targets.append(target)
        reported.append(R.position.copy())
        true.append(L.position.copy())
        rotation.append(pose_error(R, L).rotation_rad)
    return AbsoluteErrorResult(targets, np.array(reported), np.array(true), np.array(rotation))
