"""Synthetic calibration data with known truth and the source documents' noise levels.

The tests and ``cell bench calibration`` use these to show how well each method
recovers a known transform. Noise models (σ are 1σ, per coordinate or per axis):

- LTD800 position: ±10 ppm 2σ of the distance for a static target (thesis table 5.5),
  so σ = 5 ppm × distance, 20 µm at 4 m; isotropic (the specification is per
  coordinate and does not split range from angle).
- LTD800 orientation: ±0.02° 2σ (table 5.5), so σ = 0.01° per axis, about the reflector.
- Robot report, "resolution" regime: the IRB4400 makes relative motions of ≈ 5 µm
  (thesis 5.1.1); the report is modelled as σ = 5 µm per coordinate and 10 µrad per
  axis (5 µm over a 0.5 m wrist) of white error between report and truth.
- Robot report, "absolute" regime: the same plus a pose-dependent error of the
  robot's absolute accuracy, ±1 mm taken as 3σ (σ = 0.33 mm per coordinate) and
  σ = 0.01° per axis, independent from pose to pose. The calibration absorbs its mean
  into T_world_base; the rest is what the compensation loop removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cell.calibration.fit import BALL_PRISM_RADIUS_M
from cell.geometry import Pose

__all__ = [
    "LTD800_PPM_SIGMA",
    "LTD800_ROTATION_SIGMA_RAD",
    "ROBOT_ABSOLUTE",
    "ROBOT_RESOLUTION",
    "BushingData",
    "CoOptimisationData",
    "DrillFrameData",
    "RobotNoise",
    "WristCircleData",
    "bushing_data",
    "co_optimisation_data",
    "drill_frame_data",
    "noisy_point",
    "wrist_circle_data",
]

LTD800_PPM_SIGMA = 5e-6
"""1σ per coordinate as a fraction of the distance: ±10 ppm at 2σ."""

LTD800_ROTATION_SIGMA_RAD = math.radians(0.01)
"""1σ per axis of the 6DOF orientation: ±0.02° at 2σ."""


@dataclass(frozen=True)
class RobotNoise:
    """White error between the robot's reported flange pose and the true one."""

    position_sigma_m: float
    rotation_sigma_rad: float


ROBOT_RESOLUTION = RobotNoise(5e-6, 1e-5)
ROBOT_ABSOLUTE = RobotNoise(math.hypot(5e-6, 1e-3 / 3), math.hypot(1e-5, math.radians(0.01)))


def _random_rotvec(rng: np.random.Generator, sigma: float) -> NDArray[np.float64]:
    return rng.normal(0.0, sigma, 3)


def noisy_point(rng: np.random.Generator, p_world: NDArray[np.float64]) -> NDArray[np.float64]:
    """An LTD800 reading of a static point: σ = 5 ppm of its distance per coordinate."""
    p = np.asarray(p_world, dtype=float)
    distance = np.linalg.norm(p, axis=-1, keepdims=True)
    noise: NDArray[np.float64] = rng.normal(0.0, 1.0, p.shape) * LTD800_PPM_SIGMA * distance
    return p + noise


def _noisy_pose(rng: np.random.Generator, pose: Pose) -> Pose:
    rotation = pose.rotation * Rotation.from_rotvec(_random_rotvec(rng, LTD800_ROTATION_SIGMA_RAD))
    return Pose(rotation, noisy_point(rng, pose.position))


def _tracker_placement(rng: np.random.Generator, target_in_base: NDArray[np.float64]) -> Pose:
    """T_world_base for a tracker about 4 m from ``target_in_base``, floor-standing."""
    heading = rng.uniform(-math.pi, math.pi)
    tracker_in_base = target_in_base + np.array(
        [4.0 * math.cos(heading), 4.0 * math.sin(heading), -0.4]
    )
    yaw = rng.uniform(-math.pi, math.pi)
    tilt = _random_rotvec(rng, math.radians(0.5))  # a levelled tripod, not a perfect one
    T_base_world = Pose(Rotation.from_rotvec(tilt) * Rotation.from_euler("z", yaw), tracker_in_base)
    return T_base_world.inv()


@dataclass(frozen=True)
class CoOptimisationData:
    T_world_base: Pose
    T_flange_reflector: Pose
    T_base_flange_reported: list[Pose]
    T_world_reflector_measured: list[Pose]

    @property
    def p_world_reflector_measured(self) -> NDArray[np.float64]:
        return np.stack([m.position for m in self.T_world_reflector_measured])


def co_optimisation_data(
    rng: np.random.Generator,
    pairs: int = 30,
    robot: RobotNoise = ROBOT_RESOLUTION,
    tracker_noise: bool = True,
    max_tilt_deg: float = 30.0,
) -> CoOptimisationData:
    """Pairs of reported flange poses and 6DOF measurements over an IRB4400 workspace.

    Flange positions fill a box 0.9-1.7 m ahead of the base, ±0.7 m across and 0.5-1.7 m
    high; the flange points forward (tool0 at home, z along base x) turned by up to
    ``max_tilt_deg`` about a random axis. The reflector sits ≈ 0.2 m from the flange.
    """
    T_flange_reflector = Pose.from_rotvec(
        rng.uniform([-0.08, -0.15, 0.05], [0.08, 0.15, 0.20]), _random_rotvec(rng, 0.5)
    )
    T_world_base = _tracker_placement(rng, np.array([1.3, 0.0, 1.1]))
    home = Rotation.from_euler("y", 90.0, degrees=True)  # tool0 of the IRB4400 at home
    reported, measured = [], []
    for _ in range(pairs):
        axis = rng.normal(size=3)
        tilt = axis / np.linalg.norm(axis) * math.radians(rng.uniform(0.0, max_tilt_deg))
        position = rng.uniform([0.9, -0.7, 0.5], [1.7, 0.7, 1.7])
        T_base_flange = Pose(Rotation.from_rotvec(tilt) * home, position)
        report_error = Pose.from_rotvec(
            rng.normal(0.0, robot.position_sigma_m, 3),
            _random_rotvec(rng, robot.rotation_sigma_rad),
        )
        reported.append(T_base_flange @ report_error)
        truth = T_world_base @ T_base_flange @ T_flange_reflector
        measured.append(_noisy_pose(rng, truth) if tracker_noise else truth)
    return CoOptimisationData(T_world_base, T_flange_reflector, reported, measured)


@dataclass(frozen=True)
class BushingData:
    T_world_bushing: Pose
    tip_points: NDArray[np.float64]
    front_points: NDArray[np.float64]
    sleeve_points: NDArray[np.float64]
    sleeve_radius_m: float
    sink_depth_m: float


def bushing_data(
    rng: np.random.Generator,
    tip: int = 5,
    front: int = 12,
    sleeve: int = 16,
    noise: bool = True,
) -> BushingData:
    """Ball-prism centres on a drill bushing ≈ 4 m from the tracker (thesis fig. 6.3).

    A 6 mm hole with a 0.3 mm chamfer lets the 19.05 mm ball sink d = r − √(r² − 3.3²)
    ≈ 0.29 mm; the front face is probed on an annulus of 5-12 mm radius; the sleeve
    (radius 10 mm) 15-60 mm behind the face all round.
    """
    r = BALL_PRISM_RADIUS_M
    sink = r - math.sqrt(r**2 - 0.0033**2)
    sleeve_radius = 0.010
    T_world_bushing = Pose(
        Rotation.random(random_state=rng), rng.normal(0.0, 1.0, 3) / math.sqrt(3) * 4.0
    )
    tip_local = np.tile([0.0, 0.0, r - sink], (tip, 1))
    angle = rng.uniform(0.0, 2 * math.pi, front)
    radius = rng.uniform(0.005, 0.012, front)
    front_local = np.column_stack(
        [radius * np.cos(angle), radius * np.sin(angle), np.full(front, r)]
    )
    angle = rng.uniform(0.0, 2 * math.pi, sleeve)
    rho = sleeve_radius + r
    sleeve_local = np.column_stack(
        [rho * np.cos(angle), rho * np.sin(angle), rng.uniform(-0.060, -0.015, sleeve)]
    )
    sets = [T_world_bushing.apply(p) for p in (tip_local, front_local, sleeve_local)]
    if noise:
        sets = [noisy_point(rng, p) for p in sets]
    tip_points, front_points, sleeve_points = sets
    return BushingData(
        T_world_bushing, tip_points, front_points, sleeve_points, sleeve_radius, sink
    )


@dataclass(frozen=True)
class DrillFrameData:
    T_world_frame: Pose
    top_points: NDArray[np.float64]
    front_points: NDArray[np.float64]
    upper_points: NDArray[np.float64]


def drill_frame_data(
    rng: np.random.Generator, top: int = 10, front: int = 6, upper: int = 6, noise: bool = True
) -> DrillFrameData:
    """Ball-prism centres on the drill plate's corner (thesis fig. 6.4), ≈ 4 m away.

    The frame's axes point into the plate: the top face is z = 0 (ball at z = −r over
    0.02-0.40 × 0.02-0.30 m), the front side x = 0, the upper side y = 0, and the plate
    is 30 mm thick (side probes at z = 5-25 mm).
    """
    r = BALL_PRISM_RADIUS_M
    T_world_frame = Pose(
        Rotation.random(random_state=rng), rng.normal(0.0, 1.0, 3) / math.sqrt(3) * 4.0
    )
    top_local = np.column_stack(
        [rng.uniform(0.02, 0.40, top), rng.uniform(0.02, 0.30, top), np.full(top, -r)]
    )
    front_local = np.column_stack(
        [np.full(front, -r), rng.uniform(0.02, 0.30, front), rng.uniform(0.005, 0.025, front)]
    )
    upper_local = np.column_stack(
        [rng.uniform(0.02, 0.40, upper), np.full(upper, -r), rng.uniform(0.005, 0.025, upper)]
    )
    sets = [T_world_frame.apply(p) for p in (top_local, front_local, upper_local)]
    if noise:
        sets = [noisy_point(rng, p) for p in sets]
    return DrillFrameData(T_world_frame, *sets)


@dataclass(frozen=True)
class WristCircleData:
    T_world_flange: Pose
    p_flange_smr: NDArray[np.float64]
    d_a6_m: float
    a6_points: NDArray[np.float64]
    a5_points: NDArray[np.float64]
    p0: NDArray[np.float64]


def wrist_circle_data(
    rng: np.random.Generator,
    a6_steps: int = 24,
    a5_steps: int = 19,
    axis_offset_m: float = 0.0,
    noise: bool = True,
) -> WristCircleData:
    """SMR positions while A6 turns a full circle and A5 sweeps ±90° (Bath sec. 3, fig. 4).

    Joint 6 turns about flange z and joint 5 about flange y through the wrist centre,
    d_A6 = 0.14 m behind the flange (IRB4400, thesis appendix B); ``axis_offset_m``
    moves the A5 axis off the A6 axis (Bath: "not necessarily intersecting").
    """
    d_a6 = 0.14
    home = Rotation.from_euler("y", 90.0, degrees=True) * Rotation.from_rotvec(
        _random_rotvec(rng, 0.05)
    )
    T_base_flange = Pose(home, [1.2, 0.1, 1.4])
    T_world_flange = _tracker_placement(rng, np.array([1.2, 0.1, 1.4])) @ T_base_flange
    p_flange_smr = rng.uniform([-0.12, -0.12, 0.02], [0.12, 0.12, 0.15])
    a6 = [
        Pose.from_rotvec([0, 0, 0], [0, 0, q])
        for q in np.linspace(0, 2 * math.pi, a6_steps, endpoint=False)
    ]
    a6_points = np.stack([(T_world_flange @ j).apply(p_flange_smr) for j in a6])
    wrist = Pose.from_translation([axis_offset_m, 0.0, -d_a6])  # A5 axis origin in flange
    a5 = [
        wrist @ Pose.from_rotvec([0, 0, 0], [0, q, 0]) @ wrist.inv()
        for q in np.linspace(-math.pi / 2, math.pi / 2, a5_steps)
    ]
    a5_points = np.stack([(T_world_flange @ j).apply(p_flange_smr) for j in a5])
    p0 = T_world_flange.apply(p_flange_smr)
    if noise:
        a6_points, a5_points, p0 = (noisy_point(rng, p) for p in (a6_points, a5_points, p0))
    return WristCircleData(T_world_flange, p_flange_smr, d_a6, a6_points, a5_points, p0)
