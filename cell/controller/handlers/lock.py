"""``unlock`` and ``lock``: a docked module's brakes through the PLC (fig. 8.6c, f).

The PLC refuses an unlock unless the chuck is clamped on that module (the interlock's
reason ends the task); the module's own sensor must then confirm the new state. A lock
after an adjust that left its module at rest under soft servo brakes it there, then ends
the soft servo (`cell.controller.handlers.rest`).
"""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.context import ControllerContext
from cell.controller.handlers.base import ControllerHandler
from cell.controller.handlers.rest import end_rest
from cell.report import Residual
from cell.tasks.core import LockTask, UnlockTask


class UnlockHandler(ControllerHandler[UnlockTask]):
    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc = ctx.clients.plc
        plc.unlock(task.module)
        plc.wait_input(f"locked.{task.module}", False, timeout_s=ctx.settings.plant_timeout_s)
        ctx.plant.unlocked.add(task.module)
        yield


class LockHandler(ControllerHandler[LockTask]):
    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc = ctx.clients.plc
        plc.lock(task.module)
        plc.wait_input(f"locked.{task.module}", True, timeout_s=ctx.settings.plant_timeout_s)
        ctx.plant.unlocked.discard(task.module)
        if ctx.plant.resting == task.module:
            end_rest(ctx, "locked at rest")
        ctx.sleep(task.settle_s)
        self.truth_residual = truth_after(ctx, task.module)
        yield


def truth_after(ctx: ControllerContext, module: str) -> Residual | None:
    """Simulation only: the module's true capto against the reference it was adjusted to
    (what the brake, and the chuck's opening, did to it), or None."""
    reference = ctx.plant.adjusted_to.get(module)
    return None if reference is None else ctx.truth_residual(reference, f"{module}.capto")
