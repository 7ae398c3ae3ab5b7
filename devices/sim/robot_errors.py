"""Why the simulated IRB4400 is not where it says: its error sources and their magnitudes.

The nominal model (thesis appendix B) is what the controller believes. The true
robot differs by (thesis 5.1.1 and Bath sec. 9):

- geometry: every DH parameter and joint zero perturbed, seeded per robot;
- gravity sag: joint deflection from gravity torques over joint stiffness, and
  the mounting's tilt under the overturning moment, growing with reach
  (thesis fig. 5.3: ≈ 0.6 mm of z along a 2 m line, "the joints and mounting");
- compliance under an external wrench W at the flange: δq = K⁻¹·Jᵀ·W, and
  its moment on the mounting;
- backlash, a dead band on each axis: "the robot will not move as much as
  specified ... will not move more" (≈ 0.0075° on axis 1, fig. 5.5, and the
  ≈ 0.1 mm x step of fig. 5.3 when axis 2 reverses);
- relative resolution: small same-direction moves happen in ≈ 5 µm steps;
- the servo's tracking error and the soft servo of RAPID's SoftAct (app. A);
- stiction at joint reversals in continuous motion (Bath sec. 9), off by default.

The figures each parameter was set from are in docs/simulation-fidelity.md;
the tests in tests/sim/test_robot_fidelity.py reproduce them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.kinematics import SerialArm

__all__ = [
    "GRAVITY_MPS2",
    "IRB4400_LINKS",
    "GravityModel",
    "LinkInertia",
    "RobotErrorParams",
    "payload_wrench",
    "perturbed_arm",
]

GRAVITY_MPS2 = np.array([0.0, 0.0, -9.81])
"""Gravity in the robot base frame (the base is mounted upright)."""

_DEG = math.pi / 180.0
Vector6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class LinkInertia:
    """Mass and centre of mass of a link in its own DH frame (link i hangs on frame i)."""

    mass_kg: float
    com_m: tuple[float, float, float]


# IRB4400/60: 1040 kg in all (product specification), most of it in the foundation and
# the rotating base. The split over the arm is an estimate from its shape: the lower
# arm is a 0.89 m beam, the upper-arm housing carries the wrist motors behind the elbow,
# the forearm is a 0.88 m tube to the wrist centre. Frame axes: see cell.kinematics.
IRB4400_LINKS: tuple[LinkInertia, ...] = (
    LinkInertia(350.0, (-0.15, 0.30, 0.0)),  # rotating base (axis 1 is vertical: no torque)
    LinkInertia(120.0, (-0.445, 0.0, 0.0)),  # lower arm, from axis 2 to axis 3
    LinkInertia(130.0, (-0.10, 0.0, -0.10)),  # upper-arm housing with the wrist motors
    LinkInertia(45.0, (0.0, -0.40, 0.0)),  # forearm tube, back from the wrist centre
    LinkInertia(15.0, (0.0, 0.0, 0.06)),  # wrist housing
    LinkInertia(3.0, (0.0, 0.0, -0.02)),  # flange
)


@dataclass(frozen=True)
class RobotErrorParams:
    """Every magnitude the simulated robot's errors are drawn from (SI units, per axis 1..6).

    The geometric errors are 1σ of normal draws made once per seed; everything
    else is deterministic. Defaults are set so that the seed's experiments come
    out as the thesis measured them (docs/simulation-fidelity.md).
    """

    # Geometry, 1σ per DH parameter: an uncalibrated industrial robot (thesis 1.1.1: ±1 mm).
    length_sigma_m: float = 0.15e-3
    twist_sigma_rad: float = 0.05e-3
    offset_sigma_rad: float = 0.15e-3
    links: tuple[LinkInertia, ...] = IRB4400_LINKS
    # Gearbox stiffness: gravity sag of fig. 5.3 (≈ 0.6 mm of z along the 2 m line).
    stiffness_Nm_per_rad: Vector6 = (4.0e6, 2.0e6, 2.0e6, 3.0e5, 3.0e5, 2.0e5)
    # Mounting (foundation and base) tilt under the overturning moment: the thesis puts the
    # sag of fig. 5.3 on "the joints and mounting". Set with the axis-2 gearbox to fig. 5.3.
    mounting_stiffness_Nm_per_rad: float = 5.5e6
    # Backlash, full width of the dead band: axis 1 from fig. 5.5 (0.0071° plus the stick-slip
    # threshold measure as its 0.0075°); axes 2 and 3 from the 0.1 mm step of fig. 5.3; the
    # wrist axes are an assumption of the same order.
    backlash_rad: Vector6 = (
        0.0071 * _DEG,
        0.0055 * _DEG,
        0.0055 * _DEG,
        0.01 * _DEG,
        0.01 * _DEG,
        0.015 * _DEG,
    )
    # Stick-slip threshold per axis, about 5 µm at the flange each (thesis 5.1.1).
    resolution_rad: Vector6 = (4.5e-6, 4.5e-6, 5.8e-6, 3.2e-5, 3.2e-5, 4.5e-5)
    # Servo: the motor follows the set-point; velocity feed-forward leaves a residual
    # fraction, a lag of 2ζκ/ω ≈ 1 ms of motion, settling in ≈ 0.1 s at a fine point.
    servo_bandwidth_hz: float = 8.0
    servo_damping: float = 1.0
    feedforward_residual: float = 0.02
    # Soft servo (SoftAct): the motor's compliance grows linearly with the softness, to
    # 1/(ratio·k_gearbox) at 100 %; a new softness takes 0.5 s to reach (app. A).
    soft_servo_min_ratio: float = 0.01
    soft_servo_ramp_s: float = 0.5
    # Axis speed (≈ IRB4400/60 product specification) and acceleration (assumed).
    max_speed_rad_s: Vector6 = (
        150 * _DEG,
        150 * _DEG,
        150 * _DEG,
        225 * _DEG,
        250 * _DEG,
        330 * _DEG,
    )
    max_accel_rad_s2: Vector6 = (4.0, 4.0, 4.0, 10.0, 10.0, 15.0)
    # Stiction at reversals (devices.sim.stiction): the servo error at which the
    # proportional part alone breaks away, the integral's time to double it, and the
    # catch-up after a release. Zero (off) for the thesis's IRB4400, which showed no
    # reversal spikes (fig. 5.3); the Bath cell sets it (Bath sec. 9, fig. 31).
    stiction_rad: Vector6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    stiction_integral_s: float = 0.3
    stiction_release_s: float = 0.015

    def __post_init__(self) -> None:
        for name in ("length_sigma_m", "twist_sigma_rad", "offset_sigma_rad"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"RobotErrorParams.{name} must be ≥ 0, got {getattr(self, name)}")
        for name in (
            "stiffness_Nm_per_rad",
            "backlash_rad",
            "resolution_rad",
            "max_speed_rad_s",
            "max_accel_rad_s2",
            "stiction_rad",
        ):
            values = getattr(self, name)
            if len(values) != 6 or not all(math.isfinite(v) and v >= 0.0 for v in values):
                raise ValueError(f"RobotErrorParams.{name} needs 6 finite values ≥ 0, got {values}")
        for name in ("stiffness_Nm_per_rad", "max_speed_rad_s", "max_accel_rad_s2"):
            if min(getattr(self, name)) <= 0.0:
                raise ValueError(f"RobotErrorParams.{name} must be > 0, got {getattr(self, name)}")
        if len(self.links) != 6:
            raise ValueError(f"RobotErrorParams.links needs 6 links, got {len(self.links)}")
        if not self.mounting_stiffness_Nm_per_rad > 0.0:
            raise ValueError("RobotErrorParams.mounting_stiffness_Nm_per_rad must be > 0")
        if not (self.stiction_integral_s > 0.0 and self.stiction_release_s > 0.0):
            raise ValueError("RobotErrorParams.stiction_integral_s and _release_s must be > 0")
        if not 0.0 < self.soft_servo_min_ratio <= 1.0:
            raise ValueError("RobotErrorParams.soft_servo_min_ratio must be in (0, 1]")


def perturbed_arm(
    nominal: SerialArm, params: RobotErrorParams, rng: np.random.Generator
) -> SerialArm:
    """The true arm: each link's α, a, d and joint zero drawn around the nominal.

    The draws come in a fixed order (link by link: α, a, d, offset), so a seed
    always gives the same robot. Joint limits are the nominal ones: the
    controller enforces them on the angles it commands.
    """
    links = []
    for link in nominal.links:
        e_alpha, e_a, e_d, e_offset = rng.standard_normal(4)
        links.append(
            dataclasses.replace(
                link,
                alpha=link.alpha + params.twist_sigma_rad * e_alpha,
                a=link.a + params.length_sigma_m * e_a,
                d=link.d + params.length_sigma_m * e_d,
                offset=link.offset + params.offset_sigma_rad * e_offset,
            )
        )
    return SerialArm(links, nominal.coupling, name=f"true {nominal.name}")


class GravityModel:
    """Load torques (N·m) of gravity on the arm's links about the ABB axes.

    The torque of forces F_j at points c_j about model axis i is
    z_{i−1}·Σ_{j≥i} (c_j − o_{i−1}) × F_j; the coupling maps model torques to
    axis torques, τ_q = Cᵀ·τ_θ (virtual work). A positive torque turns the axis
    the positive way, so the gearbox deflects by δq = K⁻¹·τ. A wrench W at the
    flange adds J_qᵀ·W. Set up once per arm: it runs every 4 ms tick.
    """

    def __init__(self, arm: SerialArm, links: tuple[LinkInertia, ...]) -> None:
        self._coupling_T = arm.coupling.T.copy()
        self._masses = np.array([link.mass_kg for link in links])
        self._com_h = np.ones((6, 4, 1))
        self._com_h[:, :3, 0] = [link.com_m for link in links]
        # Row i sums links i..6: the mass and first moment beyond axis i.
        self._beyond = np.triu(np.ones((6, 6)))
        self._mass_beyond = self._beyond @ self._masses

    def torques(
        self, frames: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Axis torques, and the moment about the base origin, for the arm's link frames.

        ``frames`` are `SerialArm.frames`. The moment (N·m, base frame) is what
        the mounting carries; its horizontal part tilts the robot.
        """
        com = (frames[1:] @ self._com_h)[:, :3, 0]  # c_j in base; link j hangs on frame j
        lever = self._beyond @ (self._masses[:, None] * com)
        lever -= self._mass_beyond[:, None] * frames[:6, :3, 3]  # Σ m_j (c_j − o_{i−1})
        z = frames[:6, :3, 2]
        gz = GRAVITY_MPS2[2]
        # z · (lever × g) with g = (0, 0, g_z); row 0 is about the base origin.
        tau_model = gz * (z[:, 0] * lever[:, 1] - z[:, 1] * lever[:, 0])
        base_moment = np.array([lever[0, 1] * gz, -lever[0, 0] * gz, 0.0])
        return self._coupling_T @ tau_model, base_moment


def payload_wrench(
    frames: NDArray[np.float64], mass_kg: float, com_flange_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The payload's weight as a wrench (N, N·m) at the flange origin, base coordinates."""
    force = mass_kg * GRAVITY_MPS2
    r = frames[6, :3, :3] @ com_flange_m
    torque = np.array(
        [r[1] * force[2] - r[2] * force[1], r[2] * force[0] - r[0] * force[2], 0.0]
    )  # gravity has no x or y component, so (r × F)_z = 0
    return np.concatenate([force, torque])
