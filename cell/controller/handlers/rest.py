"""A module let to rest: where an adjusted module stays once the robot lets go of it.

An unlocked module's joints stick (static friction) and its structure is elastic, so the
robot that drags the capto to B leaves the joints behind by the wind-up z, a few tens of µm
and a few hundred µrad on a hexapod; once the chuck opens the capto springs back by z
(`devices.sim.modules`, docs/simulation.md). The loop, which sees the capto in the chuck,
cannot tell. So after it converges the robot is made compliant (SoftAct, thesis app. A)
with the module still unlocked: the wind-up pushes the capto and the soft arm back to
where the joints are, and the tracker measures that rest. Within tolerance, the robot stays
soft and the ``lock`` that must follow brakes the joints there (`end_rest` then takes the
force off the soft axes and ends SoftAct; the chuck's opening leaves the capto at the
braked joints). Otherwise SoftAct ends, the stiff robot holds the capto where the loop left
it, and one relative MoveL moves it on by D = rest⁻¹ · B in its own frame, past B by the
wind-up, so that the joints slide on to B (an integral step on the rest's error: the
robot's relative motion is accurate to a few µm, thesis 5.1, where another converged loop
would stop anywhere within its tolerance). It fails after ``rounds`` such steps. The rest's
own measurement repeats to about ±25 µm at the capto (k = 2), so near a ±30 µm tolerance
the steps partly chase noise (docs/controller.md, "The rest under soft servo").
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

from cell.compensation import LoopConfig, accepts
from cell.controller.chain import PointChain
from cell.controller.errors import LoopError
from cell.controller.handlers.dock import unload_soft_servo
from cell.controller.measure import measure_reflector
from cell.controller.motion import move_point_by
from cell.geometry import Pose, pose_error
from cell.report import Residual, RestReport
from cell.uncertainty import PointUncertainty, point_uncertainty

if TYPE_CHECKING:
    from cell.controller.context import ControllerContext

REST_SETTLE_S = 0.5
"""Wait after SoftAct has ramped before the rest is measured: the relaxing wind-up moves
the soft arm in a few tens of ms (the robot's and the module's stiffness, simulated)."""

UNLOAD_SPEED_MPS = 0.005
"""The MoveL that puts the set-point under the soft arm: a few tenths of a millimetre."""


class ModuleRest:
    """The rests of one module adjust: `rounds` of measure, then move on (see the module)."""

    def __init__(
        self,
        ctx: ControllerContext,
        task_index: int,
        module: str,
        reference: Pose,
        chain: PointChain,
        config: LoopConfig,
        *,
        rounds: int,
        settle_s: float,
        window_s: float,
        speed_mps: float,
        truth: str | None,
    ) -> None:
        self.ctx, self.task_index, self.module = ctx, task_index, module
        self.reference, self.chain, self.config, self.rounds = reference, chain, config, rounds
        self.settle_s, self.window_s, self.speed_mps = settle_s, window_s, speed_mps
        self.truth = truth
        self.measured: list[Residual] = []
        self.uncertainty: PointUncertainty | None = None
        self.moved = Pose.identity()  # the steps' product, in P's frame

    def steps(self) -> Iterator[None]:
        """Measure the rest; within tolerance, leave the robot soft for the lock (the
        plant's ``resting``); else move on by what it missed, and again."""
        ctx, robot = self.ctx, self.ctx.clients.robot
        while True:
            robot.soft_servo(True)
            accepted = False
            try:
                rest = self._relaxed()
                accepted = self._judge(rest)
            finally:
                if accepted:
                    ctx.plant.resting = self.module
                else:
                    robot.soft_servo(False)
            if accepted:
                return
            yield
            step = rest.inv() @ self.reference
            self.moved = self.moved @ step
            move_point_by(ctx, self.chain, step, speed_mps=self.speed_mps)
            yield

    def _judge(self, rest: Pose) -> bool:
        """Within tolerance by the task's decision rule; raises after the last round."""
        error = pose_error(self.reference, rest)
        self.measured.append(Residual(position_m=error.position_m, rotation_rad=error.rotation_rad))
        config = self.config
        words = (
            f"{self.module} at rest under soft servo: ε_p = {error.position_m * 1e6:.1f} µm, "
            f"ε_r = {error.rotation_rad * 1e6:.0f} µrad from B"
        )
        if accepts(config, error, self.uncertainty):
            self.ctx.note(f"{words}: within tolerance", self.task_index)
            return True
        if len(self.measured) > self.rounds:
            uncertainty = self.uncertainty.summary() if self.uncertainty else "U(P) unknown"
            raise LoopError(
                f"{words} after {self.rounds} steps on (a_p {config.position_tolerance_m * 1e6:.0f}"
                f" µm, a_r {config.rotation_tolerance_rad * 1e6:.0f} µrad; {uncertainty}): "
                "the steps chase the measurement's noise where the tolerance is near U(P), or "
                "the joints do not slide; allow more rest-rounds or a wider tolerance, and "
                "check the module's travel and friction",
                code="rest",
            )
        self.ctx.note(f"{words}: moved on by it", self.task_index)
        return False

    def _relaxed(self) -> Pose:
        """Where the capto rests with the robot soft: one window once the arm has settled."""
        ctx = self.ctx
        measurement = measure_reflector(
            ctx, self.task_index, settle_s=max(self.settle_s, REST_SETTLE_S), window_s=self.window_s
        )
        self.uncertainty = point_uncertainty(
            ctx.tracker_model,
            measurement.T_world_reflector,
            self.chain.T_reflector_P,
            self.window_s,
        )
        return self.chain.measured(measurement.T_world_reflector)

    def report(self) -> RestReport | None:
        """The figures of the rests measured, None if none was."""
        if not self.measured:
            return None
        on = pose_error(Pose.identity(), self.moved)
        moved = Residual(position_m=on.position_m, rotation_rad=on.rotation_rad)
        truth = None if self.truth is None else self.ctx.truth_residual(self.reference, self.truth)
        return RestReport(
            rounds=len(self.measured),
            residual=self.measured[-1],
            moved_on=moved,
            truth_residual=truth,
        )


def end_rest(ctx: ControllerContext, why: str) -> None:
    """End the soft servo a rest left on: take the force off the soft axes, then SoftDeact
    (thesis app. A). After the lock the braked joints keep the rest; before it (the run
    stopped, or another task came first) the module is wound up again."""
    module = ctx.plant.resting
    if module is None:
        return
    ctx.plant.resting = None
    robot = ctx.clients.robot
    try:
        unload_soft_servo(ctx, UNLOAD_SPEED_MPS)
    finally:
        robot.soft_servo(False)
    ctx.note(f"soft servo off: {module} {why}", None)
