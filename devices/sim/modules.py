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

Its joints end at the module's travel (the cell description's ``travel``, about where it is
installed): there a joint stops and the wind-up takes what the robot pushes on, as if braked.

`SimModule.contact` states the contact with the chuck where the module stands (`ContactLaw`):
the pose at which its wind-up would be zero, the stiffness of each sticking axis, the force
of each sliding one. Whoever holds the module solves its own compliance against that law in
each tick (`devices.sim.end_effector.ContactCoupling`), in one process or across agents.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.protocol import ModuleContact
from cell.se3 import matrix_from_rotvec, rotvec_from_matrix
from devices.sim.seeding import rng_for

__all__ = [
    "HEXAPOD",
    "POGO",
    "ContactLaw",
    "FrictionParams",
    "SimModule",
    "contact_law",
    "contact_message",
    "module_params",
]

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


def module_params(kind: str, spring_back: float = 1.0) -> FrictionParams:
    """The friction preset for a module kind of the cell description; ``spring_back`` the
    share of its wind-up released when the chuck opens (``[sim.errors] module_spring_back``)."""
    presets = {"hexapod": HEXAPOD, "pogo": POGO}
    try:
        preset = presets[kind]
    except KeyError:
        raise ValueError(f"unknown module kind {kind!r}; known kinds: hexapod, pogo") from None
    if spring_back == preset.spring_back_fraction:
        return preset
    return dataclasses.replace(preset, spring_back_fraction=spring_back)


@dataclass(frozen=True)
class ContactLaw:
    """What a docked module pushes back on the chuck with, as it stands: per axis of its base
    frame, a spring about ``T_world_rest`` where it sticks, the Coulomb force where it
    slides (plus viscous friction). Forces act on the chuck at the capto, in world axes.

    ``T_world_rest`` is where the capto would be with no wind-up (the joints where they
    are); a braked module sticks on every axis, as does an axis at its end stop.
    """

    module: str
    T_world_rest: NDArray[np.float64]
    R_world_module: NDArray[np.float64]
    stiffness: NDArray[np.float64]  # N/m ×3, N·m/rad ×3
    sticking: NDArray[np.bool_]
    sliding_wrench: NDArray[np.float64]  # module axes, on the chuck, for sliding axes
    viscous: NDArray[np.float64]
    locked: bool
    at_end_stop: bool = False
    static: NDArray[np.float64] = field(default_factory=lambda: np.full(6, np.inf))

    def offset(self, T_world_held: NDArray[np.float64]) -> NDArray[np.float64]:
        """The held capto from the rest pose, per module axis: m ×3, rad ×3."""
        R = self.R_world_module
        dp = R.T @ (T_world_held[:3, 3] - self.T_world_rest[:3, 3])
        dr = R.T @ rotvec_from_matrix(T_world_held[:3, :3] @ self.T_world_rest[:3, :3].T)
        return np.concatenate([dp, dr])

    def wrench(
        self, T_world_held: NDArray[np.float64], velocity: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Force and torque on the chuck (world axes, at the capto) with the capto held at
        ``T_world_held`` moving at ``velocity`` (module axes, per second)."""
        spring = -self.stiffness * self.offset(T_world_held)
        axis = np.where(self.sticking, spring, self.sliding_wrench - self.viscous * velocity)
        R = self.R_world_module
        return np.concatenate([R @ axis[:3], R @ axis[3:]])

    def stiffness_matrix(self, dt_s: float) -> NDArray[np.float64]:
        """−∂wrench/∂(held pose) over one step of ``dt_s``, world axes: the springs of the
        sticking axes and the viscous friction of the sliding ones (c/dt, implicit)."""
        k = np.where(self.sticking, self.stiffness, self.viscous / dt_s)
        R = self.R_world_module
        K = np.zeros((6, 6))
        K[:3, :3] = R @ np.diag(k[:3]) @ R.T
        K[3:, 3:] = R @ np.diag(k[3:]) @ R.T
        return K

    def deflection_m(self, T_world_held: NDArray[np.float64]) -> float:
        """How far the held capto is from its rest, in translation (a collision's measure)."""
        return float(np.linalg.norm(self.offset(T_world_held)[:3]))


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
        travel: tuple[float, ...] | None = None,
    ) -> None:
        """``travel``: ± limits of the joints about ``T_world_capto`` (x, y, z in m, then
        rx, ry, rz in rad, module axes); None: no end stops."""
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
        self._joint = np.zeros(6)  # where the joints are, from the installed pose
        self._travel = np.full(6, np.inf) if travel is None else np.array(travel, dtype=float)
        if self._travel.shape != (6,) or np.any(self._travel <= 0.0):
            raise ValueError(f"module {module_id}: travel needs six positive limits, got {travel}")
        self._at_stop = np.zeros(6, dtype=bool)
        self._sticking = np.ones(6, dtype=bool)
        self._velocity = np.zeros(6)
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
    def joints(self) -> NDArray[np.float64]:
        """Where the joints are from the installed pose, per module axis (m ×3, rad ×3)."""
        return self._joint.copy()

    @property
    def at_end_stop(self) -> bool:
        """A joint stands at the end of its travel."""
        return bool(self._at_stop.any())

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
            self._joint += disturbance  # the braked joints shift
            if self._docked:
                self._z -= disturbance  # the chuck holds the capto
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
            before = self._z.copy()
            self._friction_step(dx, velocity)
            self._end_stops(dx, before)
        self._T = np.array(T_world_capto_held, dtype=float)
        self._velocity = velocity
        wrench = -self._k * self._z - np.where(self._sticking, 0.0, self._viscous * velocity)
        return R @ wrench[:3], R @ wrench[3:]

    def _end_stops(self, dx: NDArray[np.float64], z_before: NDArray[np.float64]) -> None:
        """A joint that would pass its travel stops there; the wind-up takes the rest."""
        joint = self._joint + dx - (self._z - z_before)
        stop = np.abs(joint) > self._travel
        if stop.any():
            limit = np.sign(joint) * self._travel
            self._z = np.where(stop, z_before + dx - (limit - self._joint), self._z)
            self._sticking = self._sticking | stop
            joint = np.where(stop, limit, joint)
        self._joint = joint
        self._at_stop = stop

    def contact(self) -> ContactLaw:
        """The contact with the chuck as the module stands now (after `follow`)."""
        R = self._R_world_module
        rest = self._T.copy()
        rest[:3, 3] -= R @ self._z[:3]
        rest[:3, :3] = matrix_from_rotvec(-(R @ self._z[3:])) @ self._T[:3, :3]
        sticking = self._sticking | self._locked
        slide = np.where(sticking, 0.0, -self._k * self._z)
        return ContactLaw(
            module=self.id,
            T_world_rest=rest,
            R_world_module=R.copy(),
            stiffness=self._k.copy(),
            sticking=sticking.copy(),
            sliding_wrench=slide,
            viscous=self._viscous.copy(),
            locked=self._locked,
            at_end_stop=self.at_end_stop,
            static=self._static.copy(),
        )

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


def contact_message(law: ContactLaw) -> ModuleContact:
    """The contact law as the module agent publishes it (`cell.protocol.ModuleContact`)."""
    axes = np.eye(4)
    axes[:3, :3] = law.R_world_module

    def six(v: NDArray[np.float64]) -> tuple[float, float, float, float, float, float]:
        return tuple(float(x) for x in v)  # type: ignore[return-value]

    return ModuleContact(
        rest=PoseModel.from_pose(Pose.from_matrix_unchecked(law.T_world_rest)),
        axes=PoseModel.from_pose(Pose.from_matrix_unchecked(axes)),
        stiffness=six(law.stiffness),
        sticking=tuple(bool(x) for x in law.sticking),
        sliding_wrench=six(law.sliding_wrench),
        viscous=six(law.viscous),
        at_end_stop=law.at_end_stop,
    )


def contact_law(module: str, message: ModuleContact, locked: bool) -> ContactLaw:
    """The contact law of a module agent's truth, for the robot agent's coupling."""
    return ContactLaw(
        module=module,
        T_world_rest=message.rest.to_pose().matrix,
        R_world_module=message.axes.to_pose().rotation_matrix,
        stiffness=np.array(message.stiffness, dtype=float),
        sticking=np.array(message.sticking, dtype=bool),
        sliding_wrench=np.array(message.sliding_wrench, dtype=float),
        viscous=np.array(message.viscous, dtype=float),
        locked=locked,
        at_end_stop=message.at_end_stop,
    )
