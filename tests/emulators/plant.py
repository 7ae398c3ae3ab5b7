"""The simulated robot behind an emulated controller: what the emulators move and read back.

A controller emulator (`tests.emulators.kuka_rsi`, `tests.emulators.abb_egm`) sends the
plant's state and applies the sensor's corrections to its set-point, one 4 ms tick at a
time. `SimRobotPlant` is the simulated IRB4400 of `devices.sim.robot` alone;
`SimCellPlant` is the simulated cell's robot with everything it carries, its truth
published on the bus (so that the simulated tracker measures it), driven by the emulator
instead of by the sim robot agent.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cell.geometry import Pose
from devices.sim.robot import SimRobot

MAX_CALL_M = 0.9e-3  # SimRobot.add_correction takes at most 1 mm / 2 mrad a call
MAX_CALL_RAD = 1.8e-3


class SimRobotPlant:
    """A `SimRobot` moved only by set-point corrections (RSI_MOVECORR, EGMRunPose)."""

    def __init__(self, robot: SimRobot | None = None) -> None:
        self.robot = robot if robot is not None else SimRobot(seed=3)

    def state(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(T_base_flange reported, T_base_flange set-point, axes, axes' set-point), m, rad."""
        robot = self.robot
        setpoint = robot.setpoint_rad
        return (
            robot.reported_flange_pose().matrix,
            robot.nominal.forward_matrix(setpoint),
            robot.joints_rad,
            setpoint,
        )

    def correct(self, dp_m: NDArray[np.float64], dR: NDArray[np.float64]) -> None:
        """Move the set-point by dp (base axes) and turn it by dR about the flange."""
        angle = float(np.arccos(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0)))
        pieces = int(
            max(np.ceil(np.linalg.norm(dp_m) / MAX_CALL_M), np.ceil(angle / MAX_CALL_RAD), 1)
        )
        if pieces == 1:
            self.robot.add_correction(Pose.from_matrix_unchecked(_matrix(dp_m, dR)))
            return
        from scipy.spatial.transform import Rotation

        step = Rotation.from_matrix(dR).as_rotvec() / pieces
        piece = _matrix(dp_m / pieces, Rotation.from_rotvec(step).as_matrix())
        for _ in range(pieces):
            self.robot.add_correction(Pose.from_matrix_unchecked(piece))

    def tick(self) -> None:
        self.robot.step(0.004)

    def true_flange(self) -> NDArray[np.float64]:
        return self.robot.true_flange_pose().matrix


class SimCellPlant(SimRobotPlant):
    """The simulated cell's robot (a `SimRobotDriver` that is never opened as a driver):
    each tick also runs its end effector and publishes its truth under ``sim/**``."""

    def __init__(self, sim_driver: object) -> None:
        self.sim = sim_driver
        super().__init__(sim_driver.robot)  # type: ignore[attr-defined]

    def start(self) -> None:
        sim = self.sim
        sim.link.declare()  # type: ignore[attr-defined]
        with sim._lock:  # type: ignore[attr-defined]
            sim._publish_truth(force=True)  # type: ignore[attr-defined]

    def tick(self) -> None:
        sim = self.sim
        with sim._lock:  # type: ignore[attr-defined]
            self.robot = sim.robot  # type: ignore[attr-defined]  # a reset builds a new one
            sim._tick()  # type: ignore[attr-defined]
            sim._publish_truth()  # type: ignore[attr-defined]


def _matrix(dp: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = dp
    return T
