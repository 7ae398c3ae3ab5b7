"""``adjust``: S = B·L⁻¹·R until the point is at its reference (thesis ch. 4, 8.2)."""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.chain import Need
from cell.controller.context import PlantState, truth_body
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler, robot_needs
from cell.controller.handlers.compensated import compensated
from cell.tasks.core import AdjustTask


class AdjustHandler(ControllerHandler[AdjustTask]):
    """With ``module``, the robot drags that docked, unlocked module until its capto is at the
    reference, measured through the reflector on c2 and T_c2_capto from the docking
    (eq. 6.19): the thesis's module positioning, ±50 µm and ±0.0005 rad within 10 s."""

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def needs(self, plant: PlantState) -> list[Need]:
        return robot_needs(plant, self.task.point)

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        module = task.module
        if module is not None and (ctx.plant.docked != module or module not in ctx.plant.unlocked):
            state = "unlocked" if ctx.plant.docked == module else "docked"
            raise ControllerError(
                f"{task.label} moves {module}, which is not {state}: dock and unlock it first",
                code="module",
            )
        reference, _ = ctx.location(task.to)
        if module is not None and task.point == "capto":
            ctx.plant.adjusted_to[module] = reference
        chain = ctx.chain(task.point, task.label)
        yield from compensated(
            self,
            reference,
            chain,
            speed_mps=task.speed_mps,
            truth=truth_body(task.point, task.module or ctx.plant.docked),
        )
