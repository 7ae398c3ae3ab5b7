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

from cell.path import ToolPath

__all__ = [
    "Correction",
    "CycleHandler",
    "MotionDone",
    "MotionKind",
    "RealtimeDriver",
    "RobotCycle",
    "RobotDriver",
    "RobotReport",
]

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


@dataclass(frozen=True)
class RobotCycle:
    """One interpolation cycle of a driver with real-time correction (RSI IPOC, EGM seqno).

    The driver's side of the loop is described in docs/realtime.md. ``T_base_flange`` is
    what the encoders say (actual);
    ``T_base_flange_planned`` is the interpolator's set-point *without* the real-time
    correction (RSI's RSol less RKorr, EGM's planned pose), None if the controller does not
    report it; ``joints_planned_rad`` is the axis set-point the controller commands, with
    the correction.
    """

    index: int
    t_s: float  # time.monotonic() of the robot instant this cycle reports
    T_base_flange: NDArray[np.float64]
    T_base_flange_planned: NDArray[np.float64] | None
    joints_rad: tuple[float, float, float, float, float, float]
    joints_planned_rad: tuple[float, float, float, float, float, float] | None
    moving: bool


@dataclass(frozen=True)
class Correction:
    """The cumulative set-point offset of the flange in base, and the speed override.

    Cumulative, as the Bath seed's corrections are (5.1: the whole behaves as PI):
    ``translation_m`` is added to the flange position, ``rotation_rad`` (a rotation vector)
    turns the flange about its own point. ``override`` in (0, 1] scales the path speed
    (automatic speed control, Bath sec. 9). ``stop`` asks the driver for a controlled stop
    of the motion (the loop's measurements went stale).
    """

    translation_m: NDArray[np.float64]
    rotation_rad: NDArray[np.float64]
    override: float = 1.0
    stop: bool = False


CycleHandler = Callable[[RobotCycle], "Correction | None"]
"""Called once per cycle from the driver's own thread; returns within the cycle, never
blocks; None holds the last correction."""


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


class RealtimeDriver(RobotDriver, Protocol):
    """A driver that owns a real-time correction cycle (the simulated robot, RSI, EGM).

    A driver without it simply lacks `set_cycle_handler`; the agent refuses a path task
    on it with a clear message.
    """

    cycle_s: float
    late_cycles: int
    """Cycles whose handler was late or raised (the last correction was held)."""

    def set_cycle_handler(self, handler: CycleHandler | None) -> None:
        """Install (or with None remove) the per-cycle handler."""
        ...

    def move_path(
        self,
        path: ToolPath,
        T_flange_tcp: NDArray[np.float64],
        *,
        speed_mps: float,
        accel_mps2: float | None,
        deadline: float | None,
    ) -> MotionDone:
        """Follow a tool path in base (the TCP at ``T_flange_tcp``) at ``speed_mps``, to its
        end; errors as `move`. The TCP must stand at the path's start."""
        ...
