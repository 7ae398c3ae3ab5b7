"""The payload on the flange and what it does to accuracy: a virtual-joint stiffness model.

Seed 004 (sec. 4.2, fig. 4): on a KUKA KR6 the heavier the payload, the larger the
position error, about 0.2 mm between 1.177 and 4.197 kg. The virtual joint method (the
seed's refs. [4], [5]) puts all of the arm's compliance into one torsion spring per
joint: a wrench W at the flange turns the joints by δq = K⁻¹·Jᵀ·W, which moves the
flange by δx = J·K⁻¹·Jᵀ·W (the Cartesian compliance C = J·K⁻¹·Jᵀ, first order). The
simulated robot (`devices.sim.robot.SimRobot._statics`) already deflects its gearboxes
that way under gravity, the payload and any external wrench; this module gives it:

- `Payload`: a mass and its centre of gravity in the flange frame (RAPID loaddata, KUKA
  LOAD_DATA), and `PayloadSchedule`, the payload changing within a task (tool change,
  pick, place; the seed's "changed every 8 steps");
- `KR6_ERROR_PARAMS` and `kr6_robot`: a simulated KR6 R900 sixx whose joint stiffness
  reproduces fig. 4 (docs/payload.md: how its figures were chosen);
- `cartesian_compliance` and `payload_deflection`: the closed form of the same model, the
  oracle the fidelity test holds the stepped robot to.

The controller never sees a `Payload` of the simulation: it knows only the tool data its
task file declares, which may be wrong (`devices.robot.sim_driver.SimRobotDriver.set_tool`
ignores loaddata, as the arm deflects under what it really carries). SI units throughout.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.kinematics import SerialArm
from cell.robots.catalog import kr6r900sixx
from devices.sim.robot_errors import GRAVITY_MPS2, LinkInertia, RobotErrorParams

if TYPE_CHECKING:
    from devices.sim.robot import SimRobot

__all__ = [
    "KR6_ERROR_PARAMS",
    "KR6_HOME_RAD",
    "KR6_LINKS",
    "SEED_004_PAYLOADS_KG",
    "SEED_004_TOOL_COG_M",
    "Payload",
    "PayloadChange",
    "PayloadSchedule",
    "cartesian_compliance",
    "kr6_robot",
    "payload_deflection",
]

_DEG = math.pi / 180.0

SEED_004_PAYLOADS_KG = (1.177, 2.197, 3.201, 4.197)
"""Seed 004 sec. 4.2: the flange tool alone, then with 1, 2 and 3 kg weights."""

SEED_004_TOOL_COG_M = (0.0, 0.0, 0.06)
"""Centre of gravity of the seed's flange tool (ball socket, adapter, weights), assumed
60 mm out along the flange's z axis: the seed gives no figure; fig. 2 shows a short
adapter carrying the weights in line with the flange."""


@dataclass(frozen=True)
class Payload:
    """What the flange carries: mass (kg) and centre of gravity in the flange frame (m)."""

    mass_kg: float
    cog_flange_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg >= 0.0):
            raise ValueError(f"payload {self.name!r}: mass must be ≥ 0 kg, got {self.mass_kg}")
        cog = tuple(float(v) for v in self.cog_flange_m)
        if len(cog) != 3 or not all(math.isfinite(v) for v in cog):
            raise ValueError(
                f"payload {self.name!r}: centre of gravity must be 3 finite coordinates in m, "
                f"got {self.cog_flange_m}"
            )
        object.__setattr__(self, "cog_flange_m", cog)

    def wrench(self, R_base_flange: NDArray[np.float64]) -> NDArray[np.float64]:
        """Its weight as a wrench (N, N·m) about the flange origin, base frame."""
        force = self.mass_kg * GRAVITY_MPS2
        r = R_base_flange @ np.asarray(self.cog_flange_m)
        return np.concatenate([force, np.cross(r, force)])

    def apply(self, robot: _Loadable) -> None:
        """Put it on a simulated robot's flange (what the arm really carries)."""
        robot.set_payload(self.mass_kg, self.cog_flange_m)


class _Loadable(Protocol):
    def set_payload(self, mass_kg: float, com_flange_m: ArrayLike) -> None: ...


ChangeKind = Literal["tool change", "pick", "place"]


@dataclass(frozen=True)
class PayloadChange:
    """At path step ``step`` the flange starts carrying ``payload``, because of ``kind``."""

    step: int
    payload: Payload
    kind: ChangeKind


@dataclass(frozen=True)
class PayloadSchedule:
    """The payload along a path of steps: ``initial``, then each change from its step on."""

    initial: Payload
    changes: tuple[PayloadChange, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        steps = [c.step for c in self.changes]
        if any(s < 0 for s in steps) or steps != sorted(set(steps)):
            raise ValueError(f"payload changes need distinct, increasing steps ≥ 0, got {steps}")

    def at(self, step: int) -> Payload:
        """The payload carried at path step ``step``."""
        payload = self.initial
        for change in self.changes:
            if change.step > step:
                break
            payload = change.payload
        return payload

    @classmethod
    def constant(cls, payload: Payload) -> PayloadSchedule:
        return cls(payload)

    @classmethod
    def every(
        cls, steps: int, payloads: Sequence[Payload], total_steps: int, kind: ChangeKind = "pick"
    ) -> PayloadSchedule:
        """Cycle through ``payloads``, changing every ``steps`` steps (seed 004 fig. 6: 8)."""
        if steps < 1 or not payloads:
            raise ValueError(f"need steps ≥ 1 and at least one payload, got {steps}, {payloads}")
        changes = tuple(
            PayloadChange(s, payloads[(s // steps) % len(payloads)], kind)
            for s in range(steps, total_steps, steps)
        )
        return cls(payloads[0], changes)


# -- a KR6-class robot --------------------------------------------------------------------
KR6_HOME_RAD = np.array([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]) * _DEG
"""KUKA's home: lower arm up, forearm ahead, flange down."""

# KR6 R900 sixx: 52 kg (data sheet), of which about 16 kg is the fixed base. The split over
# the moving links is an estimate from the arm's shape; each centre of mass is given in the
# base frame with the arm at home (mm-level guesses: they set the sag, not the payload's
# effect, which the flange's Jacobian and the stiffness carry).
_KR6_MASS_AT_HOME = (
    (14.0, (0.0, 0.0, 0.30)),  # rotating column with the A1-A3 motors
    (9.0, (0.025, 0.0, 0.6275)),  # lower arm, A2 to A3
    (8.0, (0.0, 0.0, 0.88)),  # arm housing with the A4-A6 motors, behind A4
    (3.0, (0.25, 0.0, 0.89)),  # forearm, to the wrist
    (1.5, (0.445, 0.0, 0.89)),  # wrist
    (0.3, (0.445, 0.0, 0.83)),  # flange
)


def _links_from_home(
    arm: SerialArm, home: NDArray[np.float64], masses: Sequence[tuple[float, tuple[float, ...]]]
) -> tuple[LinkInertia, ...]:
    """Link inertias in their DH frames (link i hangs on frame i) from base-frame points."""
    frames = arm.frames(home)
    links = []
    for i, (mass, point) in enumerate(masses):
        T = frames[i + 1]
        local = T[:3, :3].T @ (np.asarray(point) - T[:3, 3])
        links.append(LinkInertia(mass, (float(local[0]), float(local[1]), float(local[2]))))
    return tuple(links)


KR6_LINKS = _links_from_home(kr6r900sixx(), KR6_HOME_RAD, _KR6_MASS_AT_HOME)

KR6_ERROR_PARAMS = RobotErrorParams(
    # Absolute accuracy "2 mm" (seed 004 sec. 3): 0.6 mm and 0.6 mrad per DH parameter
    # leave 1.7 mm mean, 3.0 mm max on the working circle over seeds 0-2 (`cell bench
    # payload`, method none; docs/payload.md).
    length_sigma_m=0.6e-3,
    twist_sigma_rad=0.2e-3,
    offset_sigma_rad=0.6e-3,
    links=KR6_LINKS,
    # Joint stiffness: set so that 1.177 → 4.197 kg moves the flange by ≈ 0.2 mm over the
    # seed's working circle (fig. 4; tests/sim/test_payload.py). Of the order identified for
    # 6-kg-class arms (5e4-1e5 N·m/rad on the main axes, 1e4-2e4 on the wrist).
    stiffness_Nm_per_rad=(8.0e4, 5.0e4, 6.0e4, 1.5e4, 1.5e4, 1.0e4),
    mounting_stiffness_Nm_per_rad=5.0e6,
    # Repeatability ±0.03 mm (KR6 R900 sixx data sheet; the seed says 0.05 mm): dead bands
    # of about 20 µm at the flange on the main axes, steps of about 5 µm.
    backlash_rad=(
        0.0015 * _DEG,
        0.0015 * _DEG,
        0.002 * _DEG,
        0.004 * _DEG,
        0.004 * _DEG,
        0.006 * _DEG,
    ),
    resolution_rad=(6e-6, 6e-6, 8e-6, 3e-5, 3e-5, 4.5e-5),
    # Axis speeds from the data sheet (the ROS-Industrial limits), accelerations assumed.
    max_speed_rad_s=(360 * _DEG, 300 * _DEG, 360 * _DEG, 381 * _DEG, 388 * _DEG, 615 * _DEG),
    max_accel_rad_s2=(10.0, 10.0, 10.0, 20.0, 20.0, 30.0),
)


def kr6_robot(seed: int = 0, joints_rad: ArrayLike | None = None) -> SimRobot:
    """A simulated KR6 R900 sixx (seeded true geometry), standing at ``joints_rad`` (home)."""
    from devices.sim.robot import SimRobot

    joints = KR6_HOME_RAD if joints_rad is None else joints_rad
    return SimRobot(KR6_ERROR_PARAMS, seed=seed, joints_rad=joints, nominal=kr6r900sixx())


# -- the closed form ----------------------------------------------------------------------
def cartesian_compliance(
    arm: SerialArm, joints_rad: ArrayLike, stiffness_Nm_per_rad: ArrayLike
) -> NDArray[np.float64]:
    """C = J·K⁻¹·Jᵀ (6×6; m/N, rad/(N·m)) at the flange origin, base frame: the virtual
    joint method's compliance (seed 004 refs. [4], [5]), first order, gravity's own
    deflection of the arm left out."""
    J = arm.jacobian(np.asarray(joints_rad, dtype=float))
    k = np.asarray(stiffness_Nm_per_rad, dtype=float)
    if k.shape != (6,) or not np.all(k > 0.0):
        raise ValueError(f"stiffness needs 6 values > 0 N·m/rad, got {k}")
    return (J / k) @ J.T


def payload_deflection(
    arm: SerialArm, joints_rad: ArrayLike, stiffness_Nm_per_rad: ArrayLike, payload: Payload
) -> NDArray[np.float64]:
    """How far (m, base frame) the payload's weight moves the flange origin: (C·W)[:3]."""
    q = np.asarray(joints_rad, dtype=float)
    R = arm.forward_matrix(q)[:3, :3]
    return (cartesian_compliance(arm, q, stiffness_Nm_per_rad) @ payload.wrench(R))[:3]
