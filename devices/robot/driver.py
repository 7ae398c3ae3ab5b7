"""What the robot agent needs of a robot controller: reports, motions, stop, tool, soft servo.

The simulated IRB4400 (`devices.robot.sim_driver`) is one implementation; the KUKA RSI
(`devices.robot.rsi`) and ABB EGM (`devices.robot.egm`) drivers are two more, and also
`RealtimeRobotDriver`s: they own the robot's 4 ms cycle and take the path-compensation
loop's `Correction` in it (docs/drivers.md).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from cell.kinematics import JointLimitError, KinematicsError
from cell.path import ToolPath
from cell.protocol import ErrorCode
from devices.agent import DriverError, EventSink

__all__ = [
    "Correction",
    "CycleHandler",
    "MotionDone",
    "MotionKind",
    "PathDriver",
    "RealtimeRobotDriver",
    "RobotCycle",
    "RobotDriver",
    "RobotReport",
    "planning_refusals",
]

MotionKind = Literal["MoveL", "MoveJ"]


@contextmanager
def planning_refusals() -> Iterator[None]:
    """A motion planner's refusal as the agent's answer: the joint limit, out of reach, or a
    bad request (`KinematicsError` is a `ValueError`: the order matters)."""
    try:
        yield
    except JointLimitError as exc:
        raise DriverError(ErrorCode.JOINT_LIMIT, str(exc)) from None
    except KinematicsError as exc:
        raise DriverError(ErrorCode.UNREACHABLE, str(exc)) from None
    except ValueError as exc:
        raise DriverError(ErrorCode.BAD_REQUEST, str(exc)) from None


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
    """One interpolation cycle of a robot controller, as the driver that owns the cycle sees it.

    ``index`` is the driver's cycle counter (RSI IPOC, EGM seqno, the simulation's tick);
    ``t_s`` the ``time.monotonic()`` of the robot instant reported. Poses are T_base_flange
    (4×4, m): the reported one and the interpolator's set-point (RSI RSol, EGM planned).
    """

    index: int
    t_s: float
    T_base_flange: NDArray[np.float64]
    T_base_flange_planned: NDArray[np.float64] | None
    joints_rad: tuple[float, float, float, float, float, float]
    joints_planned_rad: tuple[float, float, float, float, float, float] | None
    moving: bool


@dataclass(frozen=True)
class Correction:
    """The cumulative set-point offset of the flange in the robot base frame (Bath 5.1).

    ``translation_m`` (3,) is added to the set-point's position; ``rotation_rad`` (3,), a
    rotation vector in base axes, turns the set-point about its own origin. ``override`` in
    (0, 1] scales the programmed speed (automatic speed control, Bath 9); 1.0 is none.
    ``stop`` asks for a controlled stop of the motion on its path (the loop's measurements
    went stale, Bath 5: as RSI stops a path whose sensor stopped answering).
    """

    translation_m: NDArray[np.float64]
    rotation_rad: NDArray[np.float64]
    override: float = 1.0
    stop: bool = False


CycleHandler = Callable[[RobotCycle], "Correction | None"]
"""Called once per interpolation cycle from the driver's own thread; returns the cumulative
correction, or None to hold the last one. It must return well within the cycle."""


class RobotDriver(Protocol):
    """A robot controller as the agent drives it. Errors are `devices.agent.DriverError`.

    ``open`` starts the reports: ``on_report`` is called from the driver's own thread at
    the controller's rate (250 Hz for an IRB4400 on EGM/RSI); it must return quickly.
    """

    def open(
        self, on_report: Callable[[RobotReport], None], on_event: EventSink | None = None
    ) -> None: ...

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
        ``stopped`` (by `stop`, or the code `stop` was given), ``estop``, ``fault`` (the
        controller stopped it) or ``expired`` (``deadline``, a ``time.monotonic()``
        instant, passed: the robot was stopped, since nobody waits for it any more).
        """
        ...

    def stop(self, code: str = "stopped", reason: str = "by a stop command") -> None:
        """Controlled stop on the path; a robot standing still is left alone. A motion it
        ends answers ``code`` and ``reason`` (the watchdog gives its own)."""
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


class RealtimeRobotDriver(RobotDriver, Protocol):
    """A robot driver that owns a real-time cycle and takes a correction every cycle.

    Contract shared with the path-compensation loop (docs/drivers.md): without a handler,
    or when it raises or is late, the driver holds the last correction and counts the
    cycle as late; it enforces its own per-cycle and total limits and reports clamping.
    """

    @property
    def cycle_s(self) -> float:
        """The interpolation cycle, s (0.004 for RSI, EGM and the simulated robot)."""
        ...

    def set_cycle_handler(self, handler: CycleHandler | None) -> None:
        """Register the per-cycle handler (None removes it: the correction is held)."""
        ...


class PathDriver(RealtimeRobotDriver, Protocol):
    """A real-time driver that also runs continuous tool paths (the simulated robot, RSI and
    EGM: every driver with a real-time cycle).

    ``T_base_flange_planned`` of its cycles is the programmed set-point without the
    correction; ``late_cycles`` counts the answers that came back late (docs/realtime.md).
    """

    @property
    def late_cycles(self) -> int: ...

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
