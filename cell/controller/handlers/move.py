"""``move``: a control point to a location, straight or closed through the tracker (7.3)."""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.chain import REFLECTOR_MOUNTS, Need
from cell.controller.context import PlantState, truth_body
from cell.controller.handlers.base import ControllerHandler, robot_needs
from cell.controller.handlers.compensated import compensated
from cell.controller.limits import guard_carried_module
from cell.controller.motion import move_point
from cell.tasks.core import MoveTask


class MoveHandler(ControllerHandler[MoveTask]):
    """Uncompensated: one MoveL of P to the target through the model and the calibration.
    Compensated: that, then S = B·L⁻¹·R until within tolerance."""

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def needs(self, plant: PlantState) -> list[Need]:
        if self.task.compensated:
            return robot_needs(plant, self.task.point)
        return [Need("T_world_base")]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        if task.pose is not None:
            target = task.pose.to_pose()
        else:
            assert task.to is not None  # the task checks made sure
            target, _ = ctx.location(task.to)
        module = ctx.plant.docked if task.point == "capto" else None
        if task.compensated:
            chain = ctx.chain(task.point, task.label)
            yield from compensated(
                self,
                target,
                chain,
                speed_mps=task.speed_mps,
                truth=truth_body(task.point, module),
            )
            return
        mount = ctx.plant.reflector_on if ctx.plant.reflector_on in REFLECTOR_MOUNTS else "c2"
        chain = ctx.relations.chain(task.point, mount)
        guard_carried_module(ctx, chain, target, f"{task.label} to its target")
        move_point(ctx, chain, target, speed_mps=task.speed_mps)
        self.truth_residual = ctx.truth_residual(target, truth_body(task.point, module))
        yield
