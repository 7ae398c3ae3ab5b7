"""A tiny kinematic robot for world tests: exact geometry, linear compliance, straight moves."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose


class KinematicRobot:
    """Moves its flange in straight lines at a speed; deflects linearly under a wrench.

    Orientation jumps to the target at the start of a move (tests only move in position
    or stay still). The true flange is the commanded one plus compliance · force; the
    reported one is the commanded one.
    """

    def __init__(self, T_base_flange: Pose, compliance_m_per_N: float = 1e-6) -> None:
        self._T = T_base_flange.matrix
        self._target = self._T.copy()
        self._speed = 0.0
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self.compliance_m_per_N = compliance_m_per_N
        self.payload: tuple[float, NDArray[np.float64]] = (0.0, np.zeros(3))
        self.stops = 0

    @property
    def moving(self) -> bool:
        return not np.allclose(self._T[:3, 3], self._target[:3, 3], atol=1e-12, rtol=0.0)

    @property
    def settled(self) -> bool:
        return not self.moving

    @property
    def joints_rad(self) -> NDArray[np.float64]:
        return np.zeros(6)

    @property
    def external_force_N(self) -> NDArray[np.float64]:
        return self._force.copy()

    def move_l(self, target: Pose, speed_mps: float) -> None:
        self._target = target.matrix
        self._T[:3, :3] = self._target[:3, :3]
        self._speed = speed_mps

    def step(self, dt_s: float) -> None:
        delta = self._target[:3, 3] - self._T[:3, 3]
        distance = float(np.linalg.norm(delta))
        travel = self._speed * dt_s
        self._T[:3, 3] = (
            self._target[:3, 3]
            if distance <= travel
            else (self._T[:3, 3] + delta * (travel / distance))
        )

    def stop(self) -> None:
        self.stops += 1
        self._target = self._T.copy()

    def reported_flange_pose(self) -> Pose:
        return Pose.from_matrix(self._T)

    def true_flange_pose(self) -> Pose:
        m = self._T.copy()
        m[:3, 3] += self.compliance_m_per_N * self._force
        return Pose.from_matrix(m)

    wrench_lag_ticks = 1  # the true flange gives way at once

    def flange_compliance(self) -> NDArray[np.float64]:
        """Compliant in translation only (torques do not turn it)."""
        return np.diag([self.compliance_m_per_N] * 3 + [0.0] * 3)

    def set_external_wrench(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> None:
        self._force = np.asarray(force_N, dtype=float).copy()
        self._torque = np.asarray(torque_Nm, dtype=float).copy()

    def set_payload(self, mass_kg: float, com_flange_m: ArrayLike) -> None:
        self.payload = (mass_kg, np.asarray(com_flange_m, dtype=float))
