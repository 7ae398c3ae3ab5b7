"""Clamping a locked module off its Capto, stiff and under soft servo: who gives way.

The chuck centres the module's Capto on its seat; a misalignment left by the docking's
alignment is then taken up by two springs in series, the locked module's wind-up K and the
robot's compliance C at the Capto. Eq. 6.19 measures the chuck's relation with the module
assumed where it was probed, so whatever the module gives way is built into T_c2_capto
(docs/controller.md). Soft servo (RAPID SoftAct, thesis app. A) makes the robot give way
instead.

The experiment aligns the chuck's seat (by the simulation's truth, to a few µm) at a chosen
misalignment from the locked hexapod's Capto, measures the robot's compliance at the Capto by
loading it with known wrenches (the chuck open), clamps, and compares where the contact
settles with the series-spring equilibrium z = (I + C·K)⁻¹·m of the measured C: the coupling
is right if the module's wind-up z is that, and stable if the wrench then stays still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cell.celldesc import load_cell
from cell.geometry import Pose
from cell.se3 import rotvec_from_matrix
from devices.sim.robot import SimRobot
from devices.sim.world import ROBOT_TICK_S, SimWorld

__all__ = ["MISALIGNMENT", "SOFTACT", "ClampResult", "clamp_locked_module", "describe"]

MISALIGNMENT = Pose.from_rotvec([0.4e-3, -0.3e-3, 0.0], [1.5e-3, -1.0e-3, 0.5e-3])
"""Seat from the Capto: 0.5 mm and 1.9 mrad, about what docking through the nominal mounts
leaves (docs/controller.md: about 1.7 mrad per axis), within the taper's 2 mm / 1°."""

SOFTACT = {1: 70.0, 2: 100.0, 3: 100.0, 4: 100.0, 5: 100.0, 6: 100.0}
"""The thesis's SoftAct settings (app. A: SoftAct 1,70; SoftAct 2..6,100)."""

PROBE_FORCE_N, PROBE_TORQUE_NM = 300.0, 30.0  # the contact's order: the robot is linear
SETTLE_S = 0.3
CLAMPED_S = 2.0
RIPPLE_S = 0.2


@dataclass(frozen=True)
class ClampResult:
    """Where the contact settled, per axis of the module's base frame (m ×3, rad ×3)."""

    soft: bool
    misalignment: NDArray[np.float64]  # the seat from the Capto before clamping
    wind_up: NDArray[np.float64]  # how far the chuck pushed the locked module
    equilibrium: NDArray[np.float64]  # the series-spring oracle, (I + C·K)⁻¹·m
    ripple_N: float  # peak-to-peak of the contact force over the last 0.2 s
    ripple_Nm: float
    force_N: float  # the contact force when settled

    @property
    def push_position_m(self) -> float:
        return float(np.linalg.norm(self.wind_up[:3]))

    @property
    def push_rotation_rad(self) -> float:
        return float(np.linalg.norm(self.wind_up[3:]))

    @property
    def equilibrium_error(self) -> float:
        """‖z − z*‖ / ‖z*‖, translation and rotation taken in their own units, the worst."""
        z, e = self.wind_up, self.equilibrium
        return max(
            float(np.linalg.norm(z[:3] - e[:3]) / np.linalg.norm(e[:3])),
            float(np.linalg.norm(z[3:] - e[3:]) / np.linalg.norm(e[3:])),
        )


def _robot(world: SimWorld) -> SimRobot:
    """The simulated IRB4400 that `SimWorld.from_cell` builds."""
    robot = world.robot
    assert isinstance(robot, SimRobot)
    return robot


def _settle(world: SimWorld, timeout_s: float = 30.0) -> None:
    robot = world.robot
    if not world.run_until(lambda w: not robot.moving and robot.settled, timeout_s):
        raise RuntimeError(f"the robot did not settle within {timeout_s} s")


def _seat(world: SimWorld) -> NDArray[np.float64]:
    return world.end_effector.seat()


def _offset(
    R: NDArray[np.float64], T_from: NDArray[np.float64], T_to: NDArray[np.float64]
) -> NDArray[np.float64]:
    """T_to from T_from per module axis: translation, rotation vector."""
    dp = R.T @ (T_to[:3, 3] - T_from[:3, 3])
    dr = R.T @ rotvec_from_matrix(T_to[:3, :3] @ T_from[:3, :3].T)
    return np.concatenate([dp, dr])


def _align(world: SimWorld, desired: NDArray[np.float64]) -> None:
    """Bring the chuck's true seat onto ``desired`` (truth feedback, a few MoveL)."""
    robot = _robot(world)
    for _ in range(6):
        seat = _seat(world)
        T_world_flange = world.end_effector.T_world_flange
        error = desired @ np.linalg.inv(seat)  # world side
        correction = np.linalg.inv(T_world_flange) @ error @ T_world_flange
        command = robot.reported_flange_pose().matrix @ correction
        robot.move_l(Pose.from_matrix_unchecked(command), 0.05)
        _settle(world)


def _probe_compliance(world: SimWorld, R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The robot's compliance at the seat, module axes, measured: the robot alone (nothing
    held, the world's contacts not stepped) loaded with known wrenches at the seat, and the
    true seat's displacement under each."""
    robot = world.robot
    truth = world.truth
    T_world_base = truth.T_world_base.matrix
    T_flange_seat = truth.T_flange_mount["chuck"].matrix @ truth.T_chuck_capto.matrix

    def seat() -> NDArray[np.float64]:
        return T_world_base @ robot.true_flange_pose().matrix @ T_flange_seat

    R_base_world = T_world_base[:3, :3].T
    C = np.zeros((6, 6))
    for axis in range(6):
        w = np.zeros(6)  # module axes, at the seat
        w[axis] = PROBE_FORCE_N if axis < 3 else PROBE_TORQUE_NM
        shifts = []
        for sign in (1.0, -1.0):  # ± cancels what the servo still creeps meanwhile
            robot.step(SETTLE_S)
            rest = seat()
            f, tau = sign * (R @ w[:3]), sign * (R @ w[3:])
            r = rest[:3, 3] - (T_world_base @ robot.true_flange_pose().matrix)[:3, 3]
            robot.set_external_wrench(R_base_world @ f, R_base_world @ (tau + np.cross(r, f)))
            robot.step(SETTLE_S)
            shifts.append(_offset(R, rest, seat()))
            robot.set_external_wrench(np.zeros(3), np.zeros(3))
        C[:, axis] = (shifts[0] - shifts[1]) / (2.0 * w[axis])
    robot.step(SETTLE_S)
    return C


def clamp_locked_module(
    seed: int = 7, soft: bool = False, misalignment: Pose = MISALIGNMENT, module: str = "hexapod-1"
) -> ClampResult:
    """Align the open chuck at ``misalignment`` from the locked module's Capto, clamp."""
    cell = load_cell()
    cell = cell.model_copy(update={"sim": cell.sim.model_copy(update={"seed": seed})})
    world = SimWorld.from_cell(cell)
    world.mount_reflector(None)
    world.plc.request_outputs({"chuck_release": True})
    world.step(0.5)
    held = world.modules[module]
    capto = held.matrix.copy()
    R = capto[:3, :3]
    _align(world, capto @ misalignment.matrix)
    if soft:
        _robot(world).soft_servo(SOFTACT)
        world.step(0.6)  # SoftAct takes 0.5 s (thesis app. A)
    C = _probe_compliance(world, R)
    world.step(SETTLE_S)
    m = _offset(R, capto, _seat(world))  # after the probes: the servo may still creep
    K = np.diag([*held.params.stiffness_N_per_m, *held.params.stiffness_Nm_per_rad])
    equilibrium = np.asarray(np.linalg.solve(np.eye(6) + C @ K, m), dtype=np.float64)
    world.plc.request_outputs({"chuck_release": False})
    world.step(CLAMPED_S - RIPPLE_S)
    wrenches = []
    for _ in range(round(RIPPLE_S / ROBOT_TICK_S)):
        world.step(ROBOT_TICK_S)
        wrenches.append(world.end_effector.contact.applied.copy())
    if world.chuck_holds != module:
        raise RuntimeError(f"the chuck did not clamp {module}: {list(world.events)[-3:]}")
    w = np.array(wrenches)
    ripple = np.ptp(w, axis=0)
    return ClampResult(
        soft=soft,
        misalignment=m,
        wind_up=held.wind_up,
        equilibrium=equilibrium,
        ripple_N=float(np.linalg.norm(ripple[:3])),
        ripple_Nm=float(np.linalg.norm(ripple[3:])),
        force_N=float(np.linalg.norm(w[-1, :3])),
    )


def describe(result: ClampResult) -> str:
    """One line for people."""
    how = "soft servo" if result.soft else "stiff"
    m = result.misalignment
    return (
        f"{how}: pushed {result.push_position_m * 1e6:.1f} µm / "
        f"{result.push_rotation_rad * 1e6:.0f} µrad of {np.linalg.norm(m[:3]) * 1e6:.0f} µm / "
        f"{np.linalg.norm(m[3:]) * 1e6:.0f} µrad; equilibrium within "
        f"{result.equilibrium_error * 100:.1f} %; ripple {result.ripple_N:.3g} N, "
        f"{result.ripple_Nm:.3g} N·m at {result.force_N:.0f} N"
    )
