"""``undock``: release the chuck from a locked module and retreat along its capto (fig. 8.6f)."""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.chain import REFLECTOR_MOUNTS
from cell.controller.handlers.base import ControllerHandler
from cell.controller.handlers.lock import truth_after
from cell.controller.motion import move_point_by
from cell.geometry import Pose
from cell.tasks.core import UndockTask


class UndockHandler(ControllerHandler[UndockTask]):
    """The PLC refuses to release a module that is unlocked; once the sensor shows it
    undocked, the chuck's capto backs out along its axis and the empty chuck closes."""

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc, settings = ctx.clients.plc, ctx.settings
        plc.release_chuck()
        plc.wait_input(f"docked.{task.module}", False, timeout_s=settings.plant_timeout_s)
        ctx.plant.docked = None
        ctx.sleep(settings.chuck_open_s)
        self.truth_residual = truth_after(ctx, task.module)  # the wind-up springs back
        yield
        mount = ctx.plant.reflector_on if ctx.plant.reflector_on in REFLECTOR_MOUNTS else "c2"
        chain = ctx.relations.chain("capto", mount)
        move_point_by(
            ctx, chain, Pose.from_translation([0.0, 0.0, task.retreat_m]), speed_mps=task.speed_mps
        )
        yield
        plc.clamp_chuck()  # de-energised: the empty chuck closes, ready for a tool
        yield
