"""The part every compensated task shares: approach, then the loop one iteration per tick."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TypeVar

from cell.controller.chain import PointChain
from cell.controller.handlers.base import ControllerHandler, residual_of
from cell.controller.motion import CompensatedMotion
from cell.geometry import Pose
from cell.tasks.model import CompensatedTask

C = TypeVar("C", bound=CompensatedTask)


def compensated(
    handler: ControllerHandler[C],
    reference: Pose,
    chain: PointChain,
    *,
    speed_mps: float,
    truth: str | None,
    via: Pose | None = None,
) -> Iterator[None]:
    """Close P onto ``reference`` through the tracker; the handler's report gets the figures.

    ``iterations`` are the corrections commanded, ``residual`` the last measured ε_p and
    ε_r (with its U(P) and the decision rule), and in simulation ``truth_residual`` the true
    error of the body ``truth`` then, and
    ``truth_loop_residual`` that of the true reflector through the chain's T_reflector_P: what
    the tracker and the loop leave, apart from the errors of the relations the chain assumes.
    ``via`` makes the approach arrive along P's axis (`CompensatedMotion.approach`).
    Raises `LoopError` (after setting the figures) when the loop ends without converging.
    """
    task, ctx = handler.task, handler.ctx
    motion = CompensatedMotion(
        ctx,
        handler.index,
        reference,
        chain,
        task.loop_config(),
        settle_s=task.settle_s,
        window_s=ctx.window(task),
        speed_mps=speed_mps,
    )
    handler.declared_payload_kg = ctx.plant.payload_kg
    motion.approach(via=via)
    handler.feedforward_m = motion.feedforward_m
    yield
    try:
        while not motion.done:
            motion.iterate()
            if not motion.done:
                yield
    finally:
        if motion.iterations:  # also when the loop failed: the figures of its last step
            last = motion.iterations[-1]
            handler.iterations = motion.corrections
            handler.residual = residual_of(last.position_error_m, last.rotation_error_rad)
            handler.uncertainty = last.uncertainty
            handler.decision_rule = task.decision_rule
            handler.feedback_message = last.reason
            if truth is not None:
                handler.truth_residual = ctx.truth_residual(reference, truth)
                handler.truth_loop_residual = ctx.truth_residual(
                    reference, "reflector", chain.T_reflector_P
                )
