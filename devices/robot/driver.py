"""What the robot agent needs of a robot controller: reports, motions, stop, tool, soft servo.

The simulated IRB4400 (`devices.robot.sim_driver`) is one implementation; a driver for a
real controller (ABB EGM or RSI for the 250 Hz reports, RAPID variables as in thesis
app. A for the motions) implements the same protocol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["MotionDone", "MotionKind", "RobotDriver", "RobotReport"]

MotionKind = Literal["MoveL", "MoveJ"]


@dataclass(frozen=True)
class RobotReport:
    """What the controller reports at one instant (thesis R: nominal FK of the encoders)."""

    t_s: float  # time.monotonic() of the instant reported
    T_base_flange: NDArray[np.float64]  # 4×4, m
    joints_rad: tuple[float, float, float, float, float, float]
    moving: bool
    settled: bool
    tool: str
    soft_servo: bool
    fault: str | None = None


@dataclass(frozen=True)
class MotionDone:
    """A finished motion: where the robot reports it ended, and how long it took."""

    T_base_flange: NDArray[np.float64]
    joints_rad: tuple[float, float, float, float, float, float]
    duration_s: float


class RobotDriver(Protocol):
    """A robot controller as the agent drives it. Errors are `devices.agent.DriverError`.

    ``open`` starts the reports: ``on_report`` is called from the driver's own thread at
    the controller's rate (250 Hz for an IRB4400 on EGM/RSI); it must return quickly.
    """

    def open(self, on_report: Callable[[RobotReport], None]) -> None: ...

    def move(
        self,
        kind: MotionKind,
        T_base_flange: NDArray[np.float64],
        *,
        speed_mps: float,
        speed_rad_s: float | None,
        zone_m: float | None,
        configuration: tuple[int, int, int, int] | None,
        deadline: float | None,
    ) -> MotionDone:
        """Run one motion to the end (fine point: settled; zone: within it) and report it.

        Raises `DriverError` with code ``unreachable``, ``joint_limit``, ``busy``,
        ``stopped`` (by `stop`), ``estop``, ``fault`` (the controller stopped it) or
        ``expired`` (``deadline``, a ``time.monotonic()`` instant, passed: the robot was
        stopped, since nobody waits for it any more).
        """
        ...

    def move_path(
        self,
        targets: list[NDArray[np.float64]],
        *,
        speed_mps: float,
        accel_mps2: float,
        zone_m: float | None,
        deadline: float | None,
    ) -> MotionDone:
        """MoveL through every flange target (4×4, base) at ``speed_mps`` without stopping
        at them, from where the robot stands (a program of MoveL with zones, blended);
        errors as `move`."""
        ...

    def stop(self) -> None:
        """Controlled stop on the path; a robot standing still is left alone."""
        ...

    def set_tool(
        self,
        name: str,
        T_flange_tool: NDArray[np.float64],
        mass_kg: float,
        cog_m: tuple[float, float, float],
    ) -> None: ...

    def soft_servo(
        self, active: bool, softness_percent: tuple[float, float, float, float, float, float]
    ) -> None:
        """SoftAct / SoftDeact; returns once the servo has reached it (0.5 s, thesis app. A)."""
        ...

    def estop(self, active: bool) -> None:
        """The cell's e-stop: stop at once and refuse motions while it is active."""
        ...

    def close(self) -> None: ...
