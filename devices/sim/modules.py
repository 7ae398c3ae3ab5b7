"""Passive fixture modules (hexapods, pogo sticks): brakes, joint friction, spring-back.

Thesis 2.3: the modules are movable in 6DOF, lockable anywhere, and have no drives: the
robot docks with a module's Capto, the module is unlocked, the robot drags it to its
reference location through its internal friction, and it is locked and released. The
thesis positions them to ±50 µm and ±0.0005 rad within 10 s this way (8.2, fig. 8.6).

Friction is elasto-plastic, per axis of the module's base frame (3 translations, 3
rotations): a stiff elastic wind-up z (the joints' and struts' compliance) carries the
force k·z while the module sticks; it breaks away at the static threshold, then slides with
the Coulomb force plus a viscous term, and sticks again when it stops. So a module that the
robot has moved and stopped keeps loading the robot with its Coulomb force (a static load the
compensation must absorb), and stick-slip makes the motion jerky at low speed.

Locked, the joints are braked and the wind-up is the module's elastic compliance: a chuck
that clamps a locked module off its Capto, or pulls on it, deflects the module against that
stiffness and the robot against its own. On release (the chuck opens) the wind-up relaxes:
the capto springs back by z, about 20 µm and 0.1-0.2 mrad for a hexapod after sliding
(Coulomb force over stiffness). Engaging a brake shifts the joints by a few µm (seeded, 3 µm
and 10 µrad 1σ per axis); docked, the shift loads the chuck and shows when it lets go. These
magnitudes are assumptions, stated so that a reader can compare them with a real module; the
thesis does not measure them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from cell.se3 import matrix_from_rotvec, rotvec_from_matrix
from devices.sim.seeding import rng_for

__all__ = ["HEXAPOD", "POGO", "FrictionParams", "SimModule", "module_params"]

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class FrictionParams:
    """A module's joint friction and brake, per axis of its base frame (SI units)."""

    coulomb_N: Vector3
    static_N: Vector3
    viscous_Ns_per_m: Vector3
    stiffness_N_per_m: Vector3
    coulomb_Nm: Vector3
    static_Nm: Vector3
    viscous_Nms_per_rad: Vector3
    stiffness_Nm_per_rad: Vector3
    stick_speed_mps: float = 1e-4  # below this a sliding axis sticks again
    stick_rate_radps: float = 1e-3
    spring_back_fraction: float = 1.0  # of the wind-up released when the chuck opens
    brake_delay_s: float = 0.2  # pneumatic brake actuation, either way
    lock_disturbance_m: float = 3e-6  # 1σ per axis when the brake engages
    lock_disturbance_rad: float = 10e-6

    def __post_init__(self) -> None:
        for name in ("coulomb_N", "static_N", "coulomb_Nm", "static_Nm"):
            if min(getattr(self, name)) < 0.0:
                raise ValueError(f"friction {name} must be ≥ 0, got {getattr(self, name)}")
        for name in ("stiffness_N_per_m", "stiffness_Nm_per_rad"):
            if min(getattr(self, name)) <= 0.0:
                raise ValueError(f"friction {name} must be > 0, got {getattr(self, name)}")
        for coulomb, static in (
            (self.coulomb_N, self.static_N),
            (self.coulomb_Nm, self.static_Nm),
        ):
            if any(s < c for c, s in zip(coulomb, static, strict=True)):
                raise ValueError(
                    f"static friction {static} must be at least the Coulomb friction {coulomb}"
                )


HEXAPOD = FrictionParams(
    # Six struts with ball joints and sliding legs: stiff, high friction, nearly isotropic.
    coulomb_N=(40.0, 40.0, 50.0),
    static_N=(60.0, 60.0, 75.0),
    viscous_Ns_per_m=(400.0, 400.0, 500.0),
    stiffness_N_per_m=(2.0e6, 2.0e6, 2.5e6),
    coulomb_Nm=(3.0, 3.0, 2.0),
    static_Nm=(4.5, 4.5, 3.0),
    viscous_Nms_per_rad=(30.0, 30.0, 20.0),
    stiffness_Nm_per_rad=(2.0e4, 2.0e4, 1.5e4),
)
"""An ART hexapod (thesis fig. 2.6a); magnitudes are assumptions of the order of 50 N."""

POGO = FrictionParams(
    # A telescopic stick on a ball joint: friction mostly along the stick (z), a slender
    # rod that is compliant sideways, a ball joint that turns easily.
    coulomb_N=(15.0, 15.0, 30.0),
    static_N=(22.0, 22.0, 45.0),
    viscous_Ns_per_m=(150.0, 150.0, 300.0),
    stiffness_N_per_m=(0.6e6, 0.6e6, 3.0e6),
    coulomb_Nm=(1.0, 1.0, 0.8),
    static_Nm=(1.5, 1.5, 1.2),
    viscous_Nms_per_rad=(10.0, 10.0, 8.0),
    stiffness_Nm_per_rad=(0.8e4, 0.8e4, 0.8e4),
)
"""An ART pogo stick (thesis fig. 2.6b); magnitudes are assumptions."""


def module_params(kind: str) -> FrictionParams:
    """The friction preset for a module kind of the cell description."""
    presets = {"hexapod": HEXAPOD, "pogo": POGO}
    try:
        return presets[kind]
    except KeyError:
        raise ValueError(f"unknown module kind {kind!r}; known kinds: hexapod, pogo") from None


class SimModule:
    """One passive module: where its capto truly is, its brake, its friction.

    The world drives it: `command_unlock` from the PLC output, `dock`/`undock` when the
    chuck clamps or opens on it, and `follow` every tick while it is docked, which moves
    the capto with the chuck (if unlocked) and returns the wrench the module puts on the
    chuck. Poses are 4×4 matrices inside, `Pose` at the API.
    """

    def __init__(
        self,
        module_id: str,
        kind: str,
        T_world_capto: Pose,
        seed: int = 0,
        params: FrictionParams | None = None,
    ) -> None:
        self.id = module_id
        self.kind = kind
        self.params = params if params is not None else module_params(kind)
        self._rng = rng_for(seed, "module", module_id)
        self._T = T_world_capto.matrix  # T_world_capto, the truth
        self._R_world_module = self._T[:3, :3].copy()  # friction axes: the module's base
        p = self.params
        self._k = np.array([*p.stiffness_N_per_m, *p.stiffness_Nm_per_rad])
        self._coulomb = np.array([*p.coulomb_N, *p.coulomb_Nm])
        self._static = np.array([*p.static_N, *p.static_Nm])
        self._viscous = np.array([*p.viscous_Ns_per_m, *p.viscous_Nms_per_rad])
        self._stick_speed = np.array([p.stick_speed_mps] * 3 + [p.stick_rate_radps] * 3)
        self._z = np.zeros(6)  # elastic wind-up: m (translation), rad (rotation)
        self._sticking = np.ones(6, dtype=bool)
        self._locked = True
        self._unlock_commanded = False
        self._brake_change_at: float | None = None
        self._docked = False

    # -- state ------------------------------------------------------------------------------
    @property
    def T_world_capto(self) -> Pose:
        """The true capto pose in world."""
        return Pose.from_matrix(self._T, f"T_world_capto of {self.id}")

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The true T_world_capto as a 4×4 matrix (read-only view)."""
        view = self._T.view()
        view.flags.writeable = False
        return view

    @property
    def locked(self) -> bool:
        """The brake is engaged (what the module's locked sensor reads)."""
        return self._locked

    @property
    def docked(self) -> bool:
        return self._docked

    @property
    def wind_up(self) -> NDArray[np.float64]:
        """The elastic wind-up per module axis: x, y, z in m, then rx, ry, rz in rad."""
        return self._z.copy()

    # -- the brake -------------------------------------------------------------------------
    def command_unlock(self, unlock: bool, t_s: float) -> None:
        """The PLC's unlock output for this module; the brake follows after its delay."""
        if unlock != self._unlock_commanded:
            self._unlock_commanded = unlock
            self._brake_change_at = t_s + self.params.brake_delay_s

    def update_brake(self, t_s: float) -> None:
        if self._brake_change_at is None or t_s < self._brake_change_at:
            return
        self._brake_change_at = None
        was_locked, self._locked = self._locked, not self._unlock_commanded
        if self._locked and not was_locked:
            p = self.params
            disturbance = np.concatenate(
                [
                    self._rng.normal(0.0, p.lock_disturbance_m, 3),
                    self._rng.normal(0.0, p.lock_disturbance_rad, 3),
                ]
            )
            if self._docked:
                self._z -= disturbance  # the braked joints shift; the chuck holds the capto
            else:
                self._displace(disturbance)
        if not self._locked:
            self._sticking[:] = True

    # -- docking ------------------------------------------------------------------------------
    def dock(self) -> None:
        """The chuck clamps on this module's capto (the world then calls `follow`)."""
        self._docked = True

    def undock(self) -> None:
        """The chuck opens: the wind-up relaxes and the capto springs back by it."""
        if not self._docked:
            return
        self._docked = False
        self._displace(-self.params.spring_back_fraction * self._z)
        self._z[:] = 0.0
        self._sticking[:] = True

    def follow(
        self, T_world_capto_held: NDArray[np.float64], dt_s: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One tick docked: the chuck holds the capto at ``T_world_capto_held`` (4×4).

        The capto goes where the chuck holds it. Unlocked, the joints slide with friction
        and the wind-up z follows the elasto-plastic law; locked, the braked joints stay and
        z is purely elastic: a chuck pulling a locked module is resisted by the wind-up
        stiffness, and clamping a locked module off its Capto deflects both it and the
        robot. Returns the force (N) and torque (N·m) on the chuck at the capto, in world.
        """
        if not self._docked:
            raise RuntimeError(f"module {self.id} is not docked; dock() it before follow()")
        R = self._R_world_module
        delta_p = R.T @ (T_world_capto_held[:3, 3] - self._T[:3, 3])
        delta_r = R.T @ rotvec_from_matrix(T_world_capto_held[:3, :3] @ self._T[:3, :3].T)
        dx = np.concatenate([delta_p, delta_r])
        velocity = dx / dt_s if dt_s > 0.0 else np.zeros(6)
        if self._locked:
            self._z += dx
            self._sticking[:] = True
        else:
            self._friction_step(dx, velocity)
        self._T = np.array(T_world_capto_held, dtype=float)
        wrench = -self._k * self._z - np.where(self._sticking, 0.0, self._viscous * velocity)
        return R @ wrench[:3], R @ wrench[3:]

    def _friction_step(self, dx: NDArray[np.float64], velocity: NDArray[np.float64]) -> None:
        """Elasto-plastic friction per axis (a reset-integrator model of stick-slip)."""
        k, z, sticking = self._k, self._z, self._sticking
        trial = z + dx
        breakaway = sticking & (k * np.abs(trial) > self._static)
        reversal = ~sticking & (dx * z < 0.0)
        stopped = ~sticking & (np.abs(velocity) < self._stick_speed)
        resticks = reversal | stopped
        sliding = (~sticking & ~resticks) | breakaway
        z[:] = np.where(sliding, np.sign(trial) * self._coulomb / k, trial)
        z[:] = np.clip(z, -self._static / k, self._static / k)
        sticking[:] = ~sliding

    def _displace(self, delta: NDArray[np.float64]) -> None:
        """Move the capto by ``delta`` (translation, rotation vector) in the module axes."""
        R = self._R_world_module
        self._T[:3, 3] += R @ delta[:3]
        self._T[:3, :3] = matrix_from_rotvec(R @ delta[3:]) @ self._T[:3, :3]
