"""Seed 004's cell in simulation: a KR6 with a ball-socket tool and weights, a laser tracker.

The robot (`devices.sim.payload.kr6_robot`) carries the seed's flange tool (fig. 2): the
tracker's target ball at the tool point, ``T_flange_tcp`` out along the flange's z axis,
and the weights on an adapter. The tracker is registered to the robot's base (its frame
is the base frame here), and measures the ball's centre with the AT901's noise.

`visit` commands the tool point to a position with the tool pointing down, as a fine
MoveL, and returns what the controller sees (R: the robot's report; L: the tracker's
measurement) beside the truth, which only the benchmark and the tests read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.geometry import Pose
from devices.sim.payload import KR6_HOME_RAD, Payload, kr6_robot

__all__ = ["TRACKER_SIGMA_M", "PayloadCell", "Visit"]

TRACKER_SIGMA_M = 5e-6
"""Per coordinate, of a 1 s window mean of the Leica AT901 (seed 004 sec. 3; its MPE is
±15 µm + 6 µm/m, of which a window of 1000 samples averages the noise)."""

TOOL_POINT_M = (0.0, 0.0, 0.10)
"""The target ball's centre in the flange frame: a 100 mm ball-socket tool (assumed)."""

SPEED_MPS = 0.5
ACCEL_MPS2 = 8.0
"""Between the polygon's vertices: a few cm, a fraction of a second each."""


@dataclass(frozen=True)
class Visit:
    """One fine point: commanded, reported (R), measured (L) and true tool point (m, base)."""

    commanded: NDArray[np.float64]
    reported: NDArray[np.float64]
    measured: NDArray[np.float64]
    true: NDArray[np.float64]


class PayloadCell:
    """A seeded KR6, its tool and a tracker; deterministic given ``seed``."""

    def __init__(self, seed: int = 0, payload: Payload | None = None) -> None:
        robot_seed, tracker_seed = np.random.SeedSequence(seed).spawn(2)
        self.seed = seed
        self.robot = kr6_robot(int(robot_seed.generate_state(1)[0]))
        self._rng = np.random.default_rng(tracker_seed)
        self.T_flange_tcp = np.eye(4)
        self.T_flange_tcp[:3, 3] = TOOL_POINT_M
        self._R_down = self.robot.nominal.forward_matrix(KR6_HOME_RAD)[:3, :3]
        self.payload = payload if payload is not None else Payload(0.0)
        self.payload.apply(self.robot)

    def set_payload(self, payload: Payload) -> None:
        """What the flange carries from now on (a tool change, a pick or a place)."""
        self.payload = payload
        payload.apply(self.robot)

    def flange_target(self, tool_point_m: ArrayLike) -> Pose:
        """T_base_flange that puts the tool point at ``tool_point_m``, the tool pointing down."""
        T = np.eye(4)
        T[:3, :3] = self._R_down
        T[:3, 3] = np.asarray(tool_point_m, dtype=float) - self._R_down @ self.T_flange_tcp[:3, 3]
        return Pose.from_matrix(T)

    def visit(self, tool_point_m: ArrayLike) -> Visit:
        """MoveL (fine) of the tool point to ``tool_point_m`` and a measurement there."""
        commanded = np.asarray(tool_point_m, dtype=float).copy()
        robot = self.robot
        robot.move_l(self.flange_target(commanded), speed_mps=SPEED_MPS, accel_mps2=ACCEL_MPS2)
        while robot.moving or not robot.settled:
            robot.step(0.02)
        reported = (robot.reported_flange_pose().matrix @ self.T_flange_tcp)[:3, 3]
        true = (robot.true_flange_pose().matrix @ self.T_flange_tcp)[:3, 3]
        measured = true + TRACKER_SIGMA_M * self._rng.standard_normal(3)
        return Visit(commanded, reported, measured, true)
