"""``adjust``: S = B·L⁻¹·R until the point is at its reference (thesis ch. 4, 8.2)."""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.chain import Need
from cell.controller.context import PlantState, truth_body
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler, robot_needs
from cell.controller.handlers.compensated import compensated
from cell.controller.handlers.rest import ModuleRest
from cell.tasks.core import AdjustTask


class AdjustHandler(ControllerHandler[AdjustTask]):
    """With ``module``, the robot drags that docked, unlocked module until its capto is at the
    reference, measured through the reflector on c2 and T_c2_capto from the docking
    (eq. 6.19): the thesis's module positioning, ±50 µm and ±0.0005 rad within 10 s. With
    ``rest-rounds`` the module is then let to rest, and moved on past B until the rest is
    within tolerance (`cell.controller.handlers.rest`): what the module keeps once the chuck
    opens."""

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
        truth = truth_body(task.point, task.module or ctx.plant.docked)
        rest = None
        if module is not None and task.rest_rounds:
            rest = ModuleRest(
                ctx,
                self.index,
                module,
                reference,
                chain,
                task.loop_config(),
                rounds=task.rest_rounds,
                settle_s=task.settle_s,
                window_s=ctx.window(task),
                speed_mps=task.speed_mps,
                truth=truth,
            )
        try:
            yield from compensated(self, reference, chain, speed_mps=task.speed_mps, truth=truth)
            if rest is not None:
                yield from rest.steps()
        finally:
            if rest is not None:
                self._at_rest(rest)

    def _at_rest(self, rest: ModuleRest) -> None:
        """The rest is what the task leaves: its measured error, U(P), and truth."""
        self.rest = rest.report()
        if self.rest is not None:
            self.residual = self.rest.residual
            self.uncertainty = rest.uncertainty
            self.truth_residual = self.rest.truth_residual
