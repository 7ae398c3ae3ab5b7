"""Passive modules: brakes, elasto-plastic joint friction, spring-back, lock disturbance."""

from __future__ import annotations

import numpy as np
import pytest

from cell.geometry import Pose
from cell.se3 import matrix_from_rotvec
from devices.sim.modules import HEXAPOD, POGO, FrictionParams, SimModule, module_params

DT = 0.004
T_WORLD_CAPTO = Pose.from_euler_zyx([3.9, 0.35, -0.25], 0.3, 0.0, 0.0)


def unlocked(kind: str = "hexapod", seed: int = 0) -> SimModule:
    module = SimModule("m", kind, T_WORLD_CAPTO, seed=seed)
    module.dock()
    module.command_unlock(True, 0.0)
    module.update_brake(1.0)
    assert not module.locked
    return module


def drag(module: SimModule, velocity_world: np.ndarray, seconds: float) -> list[np.ndarray]:
    """Move the held capto at a constant velocity; the forces on the chuck, per tick."""
    forces = []
    T = module.matrix.copy()
    for _ in range(round(seconds / DT)):
        T[:3, 3] += velocity_world * DT
        force, _ = module.follow(T, DT)
        forces.append(force)
    return forces


def in_module_axes(force_world: np.ndarray) -> np.ndarray:
    return T_WORLD_CAPTO.rotation_matrix.T @ force_world


def test_a_locked_module_resists_the_chuck_elastically_and_springs_back() -> None:
    module = SimModule("hexapod-1", "hexapod", T_WORLD_CAPTO)
    assert module.locked
    with pytest.raises(RuntimeError, match="not docked"):
        module.follow(module.matrix, DT)
    module.dock()
    pulled = module.matrix.copy()
    pulled[:3, 3] += 1e-5 * T_WORLD_CAPTO.rotation_matrix[:, 0]  # 10 µm along module x
    force, torque = module.follow(pulled, DT)
    np.testing.assert_array_equal(module.matrix, pulled)  # the chuck holds the capto
    np.testing.assert_allclose(
        in_module_axes(force), [-HEXAPOD.stiffness_N_per_m[0] * 1e-5, 0.0, 0.0], atol=1e-9
    )
    np.testing.assert_allclose(torque, 0.0, atol=1e-12)
    module.undock()  # the braked joints never moved: back to where it was
    np.testing.assert_allclose(module.matrix, T_WORLD_CAPTO.matrix, atol=1e-15)


def test_the_brake_follows_its_output_after_the_actuation_delay() -> None:
    module = SimModule("m", "hexapod", T_WORLD_CAPTO)
    module.command_unlock(True, 1.0)
    module.update_brake(1.0 + HEXAPOD.brake_delay_s / 2)
    assert module.locked
    module.update_brake(1.0 + HEXAPOD.brake_delay_s)
    assert not module.locked


def test_dragging_an_unlocked_module_meets_stiction_then_coulomb_and_viscous_friction() -> None:
    module = unlocked()
    axis_x = T_WORLD_CAPTO.rotation_matrix[:, 0]
    speed = 0.001  # 4 µm a tick: the 30 µm of wind-up takes several ticks
    forces = [in_module_axes(f)[0] for f in drag(module, speed * axis_x, 1.0)]
    np.testing.assert_allclose(module.matrix[:3, 3], T_WORLD_CAPTO.position + 0.001 * axis_x)
    assert all(f <= 0.0 for f in forces)  # it resists the motion
    peak = -min(forces)
    assert peak <= HEXAPOD.static_N[0] + 1e-9
    assert peak > HEXAPOD.coulomb_N[0]  # it sticks up to the static threshold first
    sliding = -forces[-1]
    expected = HEXAPOD.coulomb_N[0] + HEXAPOD.viscous_Ns_per_m[0] * speed
    assert sliding == pytest.approx(expected, rel=1e-9)
    # The first ticks load elastically: k·dx.
    assert -forces[0] == pytest.approx(HEXAPOD.stiffness_N_per_m[0] * speed * DT, rel=1e-9)


def test_a_module_that_stopped_keeps_loading_the_robot_with_its_coulomb_force() -> None:
    module = unlocked()
    axis_y = T_WORLD_CAPTO.rotation_matrix[:, 1]
    drag(module, 0.005 * axis_y, 0.5)
    held = drag(module, np.zeros(3), 0.5)
    assert in_module_axes(held[-1])[1] == pytest.approx(-HEXAPOD.coulomb_N[1], rel=1e-9)
    module.command_unlock(False, 10.0)
    module.update_brake(11.0)
    assert module.locked
    force, _ = module.follow(module.matrix, DT)  # locked: the wind-up still holds the chuck
    # the brake's few-µm shift changes it by k·shift
    limit = 4.0 * HEXAPOD.stiffness_N_per_m[1] * HEXAPOD.lock_disturbance_m
    assert in_module_axes(force)[1] == pytest.approx(-HEXAPOD.coulomb_N[1], abs=limit)


def test_a_reversal_first_unwinds_the_elastic_wind_up() -> None:
    module = unlocked()
    axis_x = T_WORLD_CAPTO.rotation_matrix[:, 0]
    drag(module, 0.01 * axis_x, 0.5)
    back = [in_module_axes(f)[0] for f in drag(module, -0.001 * axis_x, 0.05)]
    assert back[0] < 0.0 < back[-1]  # the force turns through zero while the joint sticks
    assert max(back) < HEXAPOD.static_N[0]


def test_release_springs_back_by_the_wind_up_tens_of_micrometres() -> None:
    module = unlocked(seed=4)
    axis_x = T_WORLD_CAPTO.rotation_matrix[:, 0]
    drag(module, 0.01 * axis_x, 0.5)
    drag(module, np.zeros(3), 0.1)
    module.command_unlock(False, 5.0)
    module.update_brake(5.0 + HEXAPOD.brake_delay_s)
    before = module.matrix[:3, 3].copy()
    module.undock()
    spring_back = module.matrix[:3, 3] - before
    along_x = float(spring_back @ axis_x)
    expected = -HEXAPOD.coulomb_N[0] / HEXAPOD.stiffness_N_per_m[0]  # -20 µm
    assert along_x == pytest.approx(expected, abs=4 * HEXAPOD.lock_disturbance_m)
    assert 10e-6 < np.linalg.norm(spring_back) < 60e-6
    np.testing.assert_array_equal(module.wind_up, 0.0)


def test_locking_a_free_module_shifts_it_by_a_few_micrometres() -> None:
    shifts = []
    for seed in range(200):
        module = SimModule("m", "pogo", T_WORLD_CAPTO, seed=seed)
        module.command_unlock(True, 0.0)
        module.update_brake(1.0)
        module.command_unlock(False, 1.0)
        module.update_brake(2.0)
        shifts.append(module.matrix[:3, 3] - T_WORLD_CAPTO.position)
    sigma = np.std(shifts, axis=0)
    np.testing.assert_allclose(sigma, POGO.lock_disturbance_m, rtol=0.2)


def test_turning_a_docked_module_meets_friction_torque() -> None:
    module = unlocked()
    T = module.matrix.copy()
    step = matrix_from_rotvec(T_WORLD_CAPTO.rotation_matrix[:, 2] * 1e-4)  # 0.1 mrad per tick
    torques = []
    for _ in range(100):
        T[:3, :3] = step @ T[:3, :3]
        _, torque = module.follow(T, DT)
        torques.append(T_WORLD_CAPTO.rotation_matrix.T @ torque)
    assert torques[-1][2] == pytest.approx(
        -(HEXAPOD.coulomb_Nm[2] + HEXAPOD.viscous_Nms_per_rad[2] * 1e-4 / DT), rel=1e-6
    )


def test_a_pogo_stick_slides_sideways_more_easily_than_a_hexapod() -> None:
    assert POGO.coulomb_N[0] < HEXAPOD.coulomb_N[0]
    assert POGO.coulomb_N[2] > POGO.coulomb_N[0]  # along the stick it is stiffer to move
    assert module_params("pogo") is POGO
    with pytest.raises(ValueError, match="unknown module kind 'tripod'"):
        module_params("tripod")
    with pytest.raises(ValueError, match="static friction"):
        FrictionParams(
            coulomb_N=(10, 10, 10),
            static_N=(5, 5, 5),
            viscous_Ns_per_m=(0, 0, 0),
            stiffness_N_per_m=(1, 1, 1),
            coulomb_Nm=(0, 0, 0),
            static_Nm=(0, 0, 0),
            viscous_Nms_per_rad=(0, 0, 0),
            stiffness_Nm_per_rad=(1, 1, 1),
        )
