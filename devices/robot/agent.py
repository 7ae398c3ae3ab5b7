"""The robot agent: `RobotState` at 250 Hz while moving and 10 Hz at rest, motion commands.

A motion command (``move_l``, ``move_j``, ``move_path``) answers once the motion has
finished (a fine point: standing still and settled; a zone: within it), or with
``reply_err`` saying why it did not: ``unreachable``, ``joint_limit``, ``busy``,
``stopped`` (a ``stop`` command), ``estop``, ``fault`` (the controller stopped it: a
collision, an unreachable correction) or ``expired`` (the querier's deadline passed, so
the robot was stopped: nobody waited for it).
This is thesis 7.1.1's ordinary program flow, MoveLSync and its "Talk" back, over the bus.

When the last controller's liveliness token vanishes (``alive/controller/*``), a motion
under way is stopped: nobody is left to close the loop or to stop it.
"""

from __future__ import annotations

import time

from cell.bus import STREAM, Bus, CommandContext
from cell.protocol import (
    Ack,
    DeviceId,
    Empty,
    EStop,
    MotionResult,
    MoveRequest,
    PathRequest,
    RobotState,
    SetTool,
    SoftServo,
)
from devices.agent import Agent
from devices.poses import matrix_of, pose_model
from devices.robot.driver import MotionKind, RobotDriver, RobotReport

__all__ = ["REST_PERIOD_S", "RobotAgent"]

REST_PERIOD_S = 0.1
"""State period of a robot standing still and settled (10 Hz); every report while moving."""


class RobotAgent(Agent):
    kind = "robot"

    def __init__(self, bus: Bus, device: DeviceId, driver: RobotDriver) -> None:
        super().__init__(bus, device)
        self.driver = driver
        self._seq = 0
        self._last_t = -1e9
        self._last: RobotReport | None = None

    def _open(self) -> None:
        self._publisher = self.bus.publisher(self.keys.state(self.device), STREAM)
        self.serve("move_l", lambda request, context: self._move("MoveL", request, context))
        self.serve("move_j", lambda request, context: self._move("MoveJ", request, context))
        self.serve("move_path", self._move_path)
        self.serve("stop", self._stop)
        self.serve("set_tool", self._set_tool)
        self.serve("soft_servo", self._soft_servo)
        self._controllers = self.bus.watch_alive(
            on_vanish=self._controller_vanished, key=self.keys.alive_kind("controller")
        )
        self.driver.open(self._on_report, self.driver_event)

    def _close(self) -> None:
        self.driver.close()

    # -- state ------------------------------------------------------------------------------
    def _on_report(self, report: RobotReport) -> None:
        last = self._last
        now = time.monotonic()
        busy = report.moving or not report.settled
        changed = last is None or (
            (last.moving, last.settled, last.tool, last.soft_servo, last.fault)
            != (report.moving, report.settled, report.tool, report.soft_servo, report.fault)
        )
        if not (busy or changed or now - self._last_t >= REST_PERIOD_S):
            return
        self._last, self._last_t = report, now
        self._publisher.put(
            RobotState(
                seq=self._seq,
                t_s=report.t_s,
                T_base_flange=pose_model(report.T_base_flange),
                joints_rad=report.joints_rad,
                moving=report.moving,
                settled=report.settled,
                tool=report.tool,
                soft_servo=report.soft_servo,
                fault=report.fault,
            )
        )
        self._seq += 1

    # -- commands ---------------------------------------------------------------------------
    def _move(
        self, kind: MotionKind, request: MoveRequest, context: CommandContext
    ) -> MotionResult:
        self.refuse_during_estop(kind)
        done = self.driver.move(
            kind,
            matrix_of(request.T_base_flange),
            speed_mps=request.speed_mps,
            speed_rad_s=request.speed_rad_s,
            zone_m=request.zone_m,
            configuration=request.configuration,
            deadline=context.deadline,
        )
        return MotionResult(
            T_base_flange=pose_model(done.T_base_flange),
            joints_rad=done.joints_rad,
            duration_s=max(done.duration_s, 0.0),
        )

    def _move_path(self, request: PathRequest, context: CommandContext) -> MotionResult:
        self.refuse_during_estop("move_path")
        done = self.driver.move_path(
            [matrix_of(target) for target in request.targets],
            speed_mps=request.speed_mps,
            accel_mps2=request.accel_mps2,
            zone_m=request.zone_m,
            deadline=context.deadline,
        )
        return MotionResult(
            T_base_flange=pose_model(done.T_base_flange),
            joints_rad=done.joints_rad,
            duration_s=max(done.duration_s, 0.0),
        )

    def _stop(self, request: Empty, context: CommandContext) -> Ack:
        self.driver.stop()
        return Ack(detail="stopped")

    def _set_tool(self, request: SetTool, context: CommandContext) -> Ack:
        self.driver.set_tool(
            request.name, matrix_of(request.T_flange_tool), request.mass_kg, request.cog_m
        )
        return Ack(detail=f"tool {request.name}")

    def _soft_servo(self, request: SoftServo, context: CommandContext) -> Ack:
        if request.active:
            self.refuse_during_estop("soft_servo")
        self.driver.soft_servo(request.active, request.softness_percent)
        return Ack(detail="soft servo on" if request.active else "soft servo off")

    def _controller_vanished(self, controller: DeviceId) -> None:
        if self._controllers.alive():
            return
        self.driver.stop()
        self.event(f"{controller} vanished and no controller is left: motion stopped", "warning")

    def on_estop(self, estop: EStop) -> None:
        self.driver.estop(estop.active)
        state = "raised" if estop.active else "cleared"
        self.event(f"e-stop {state} by {estop.source}: {estop.reason}", "warning", "estop")
