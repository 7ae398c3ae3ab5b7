"""``probe``: measure a module's or the drill frame's capto and save it (fig. 8.6a)."""

from __future__ import annotations

from collections.abc import Iterator

from cell.controller.chain import Need
from cell.controller.context import PlantState, truth_body
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler
from cell.controller.measure import measure_reflector
from cell.tasks.core import ProbeTask


class ProbeHandler(ControllerHandler[ProbeTask]):
    """T_world_capto = T_world_reflector · T_capto_reflector⁻¹, the window mean, saved.

    The location is saved under ``save-as`` with the measurement's spread and sample
    count, for the tasks after it and for later runs (a dock "with a known module
    position", thesis 8.4).
    """

    def prepare(self) -> None:
        self.ctx.relations.get("T_capto_reflector")

    def needs(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_reflector")]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        if ctx.plant.reflector_on != task.target:
            raise ControllerError(
                f"{task.label} measures the capto of {task.target}, but the reflector is on "
                f"{ctx.plant.reflector_on or 'nothing'}: a message must mount it there first",
                code="reflector",
            )
        measurement = measure_reflector(
            ctx, self.index, settle_s=task.settle_s, window_s=task.window_s
        )
        adapter = ctx.relations.get("T_capto_reflector")
        T_world_capto = measurement.T_world_reflector @ adapter.pose.inv()
        saved = ctx.store.save_location(
            task.save_as,
            T_world_capto,
            residual_position_m=measurement.std_position_m,
            residual_rotation_rad=measurement.std_rotation_rad,
            run_id=ctx.run_id,
            task_index=self.index,
            detail={
                "target": task.target,
                "n": measurement.n,
                "std_position_m": measurement.std_position_m,
                "std_rotation_rad": measurement.std_rotation_rad,
                "beam_breaks": measurement.beam_breaks,
                "T_capto_reflector": adapter.source,
            },
        )
        ctx.saved(self.index, saved, subject=task.target)
        self.saved.append(task.save_as)
        self.truth_residual = ctx.truth_residual(T_world_capto, truth_body("capto", task.target))
        self.feedback_message = (
            f"{task.save_as}: {measurement.n} samples, spread "
            f"{measurement.std_position_m * 1e6:.1f} µm / {measurement.std_rotation_rad:.2e} rad"
        )
        yield
