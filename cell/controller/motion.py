"""Motions of the controlled point: uncompensated moves, and moves closed through the tracker.

A compensated motion (thesis ch. 4, 7.3) first approaches the reference, then repeats,
one measurement at a time: settle, measure L (a window mean), take a fresh report R,
step the pure `cell.compensation.CompensationLoop`, journal the step, publish it, and
command T_base_flange = T_world_base⁻¹ · S · T_flange_P⁻¹, until ε_p ≤ a_p and ε_r ≤ a_r
or a limit ends it. A broken beam pauses the loop: its clock stops while the tracker
re-acquires (`cell.controller.measure`), and the window that saw the break is not used.

The approach. Sent through the robot's model alone, P would land as far from B as the
calibration is wrong: with the nominal T_world_base of an uncalibrated cell, about 10 mm,
which the loop's per-step saturation (2 mm, thesis 4.5.1: the robot's own deviation is
bounded by about ±2 mm) would take five steps to cover. So where the tracker sees the
reflector before the motion, the approach is itself the law: L₀ and R₀ measured where
the robot stands, S₀ = B·L₀⁻¹·R₀ commanded unsaturated, which leaves only the robot's
relative error over the approach. As a guard against a measurement of the wrong thing,
L₀ may differ from R₀ (the calibration's error at P) by at most `MODEL_ERROR_LIMIT_M`
and `MODEL_ERROR_LIMIT_RAD`; beyond that the task fails. Where the reflector is not in
view, the approach goes through the model. The loop's clock starts when the approach
has ended, so its timeout is the thesis's "within 10 s" of adjusting (8.2).
``iterations`` counts the loop's corrections after the approach; the journal holds one
more step, the measurement that ended the loop.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from cell.clients import BeamBroken, DeviceDeadline
from cell.compensation import (
    CompensationLoop,
    Iteration,
    LoopConfig,
    LoopStatus,
    steer_pose,
)
from cell.controller.chain import PointChain
from cell.controller.errors import ControllerError, LoopError
from cell.controller.limits import guard_carried_module
from cell.controller.measure import Measurement, measure_reflector, min_samples
from cell.geometry import Pose, pose_error
from cell.pose_model import PoseModel
from cell.protocol import CompensationIteration, MotionResult
from cell.uncertainty import point_uncertainty

if TYPE_CHECKING:
    from cell.controller.context import ControllerContext

UNSEEN_WHERE_IT_STANDS = ("out_of_angle", "out_of_range")
"""Tracker statuses that waiting does not mend: the reflector faces away or is too far."""

MODEL_ERROR_LIMIT_M = 0.03
MODEL_ERROR_LIMIT_RAD = 0.05
"""How far the tracker may see P from where the robot's model and the calibration put it.

A nominal T_world_base is off by about 5 mm and 0.2° per axis (floor layout), tools by a
few tenths of a millimetre; 30 mm or 3° at P means the tracker measures something else
(another reflector, a reflector on another mount) or the cell was moved: recalibrate.
"""


def move_point(
    context: ControllerContext, chain: PointChain, T_world_P: Pose, *, speed_mps: float
) -> MotionResult:
    """Send P to a world pose through the robot's model, uncompensated (MoveL)."""
    context.check()
    return context.clients.robot.move_l(
        chain.command(T_world_P),
        speed_mps=speed_mps,
        timeout_s=context.settings.motion_timeout_s,
    )


def move_point_by(
    context: ControllerContext, chain: PointChain, T_P_motion: Pose, *, speed_mps: float
) -> MotionResult:
    """Move P by ``T_P_motion`` in its own frame from where the robot reports it (MoveL)."""
    context.check()
    robot = context.clients.robot
    here = robot.state().T_base_flange.to_pose()
    return robot.move_l(
        chain.moved(here, T_P_motion),
        speed_mps=speed_mps,
        timeout_s=context.settings.motion_timeout_s,
    )


class CompensatedMotion:
    """One compensated motion of P to the reference B; the handler steps it with `iterate`."""

    def __init__(
        self,
        context: ControllerContext,
        task_index: int,
        reference: Pose,
        chain: PointChain,
        config: LoopConfig,
        *,
        settle_s: float,
        window_s: float,
        speed_mps: float,
    ) -> None:
        self.context = context
        self.task_index = task_index
        self.reference = reference
        self.chain = chain
        self.loop = CompensationLoop(reference, config)
        self.settle_s, self.window_s, self.speed_mps = settle_s, window_s, speed_mps
        self.last_measurement: Measurement | None = None
        self.feedforward_m: float | None = None
        """The payload model's correction added to the approach (m), None without one."""
        self._B = PoseModel.from_pose(reference)
        self._t0: float | None = None
        self._paused_s = 0.0

    @property
    def done(self) -> bool:
        return self.loop.status is not LoopStatus.RUNNING

    @property
    def iterations(self) -> tuple[Iteration, ...]:
        return self.loop.iterations

    @property
    def corrections(self) -> int:
        """Steer commands sent so far."""
        return sum(1 for i in self.loop.iterations if i.steer is not None)

    def approach(self, *, via: Pose | None = None) -> None:
        """Bring P near B: by the law from a measurement where the robot stands, else by the
        model (see the module docstring). The loop's clock starts when it has ended.

        ``via`` is a motion of P in its own frame, e.g. 0.1 m back along the tool axis: the
        approach first goes to the target moved by it, then straight to the target, so that
        the tool arrives along its axis rather than through the workpiece.
        """
        context, chain = self.context, self.chain
        context.sleep(self.settle_s)
        here = self._measure_here()
        target = self.reference
        measured = reported = None
        if here is not None:
            measured, reported = here
            offset = pose_error(measured, reported)
            too_far = offset.position_m > MODEL_ERROR_LIMIT_M
            if too_far or offset.rotation_rad > MODEL_ERROR_LIMIT_RAD:
                raise ControllerError(
                    f"the tracker sees {chain.point} {offset.position_m * 1e3:.1f} mm and "
                    f"{offset.rotation_rad:.4f} rad from where the robot's model puts it, more "
                    f"than the calibration can be off ({MODEL_ERROR_LIMIT_M * 1e3:g} mm, "
                    f"{MODEL_ERROR_LIMIT_RAD:g} rad): check which reflector the tracker follows "
                    "and where it is mounted, or recalibrate (T_world_base: "
                    f"{chain.sources.get('T_world_base')})",
                    code="model_error",
                )
            target = steer_pose(self.reference, measured, reported)
        target = self._feedforward(target, reported)
        guard_carried_module(
            context, chain, target, "the approach", measured=measured, reported=reported
        )
        if via is not None:
            move_point(context, chain, target @ via, speed_mps=self.speed_mps)
        move_point(context, chain, target, speed_mps=self.speed_mps)
        self._t0 = context.clock.now()

    def _feedforward(self, target: Pose, reported_here: Pose | None) -> Pose:
        """The approach shifted by the payload model's correction at B, less its correction
        where the robot stood when the law's measurement there already removed that error
        (`cell.learning.feedforward`); unchanged without a model, a declared payload, or
        where the model refuses (noted: the loop then does it all)."""
        feedforward, payload = self.context.feedforward, self.context.plant.payload_kg
        if feedforward is None:
            return target
        if payload is None:
            self.context.note(
                "no feed-forward: no tool load declared yet (a message task mounts the tool)",
                self.task_index,
            )
            return target
        at_reference = feedforward.correction(self.reference.position, payload)
        at_here = (
            np.zeros(3)
            if reported_here is None
            else feedforward.correction(reported_here.position, payload)
        )
        if at_reference is None or at_here is None:
            self.context.note(f"no feed-forward: {feedforward.refusals[-1]}", self.task_index)
            return target
        delta = at_reference - at_here
        self.feedforward_m = float(np.linalg.norm(delta))
        shifted = target.matrix.copy()
        shifted[:3, 3] += delta
        return Pose.from_matrix(shifted)

    def _measure_here(self) -> tuple[Pose, Pose] | None:
        """L and R where the robot stands, or None (with a note) if the tracker cannot see.

        A beam re-acquiring (the reflector was just mounted) is waited for once; a reflector
        out of angle or range where the robot stands is not.
        """
        context, chain = self.context, self.chain
        robot, tracker = context.clients.robot, context.clients.tracker
        reason = ""
        for _ in range(2):
            try:
                before = robot.state().seq
                result = tracker.measure(
                    window_s=self.window_s,
                    min_samples=min_samples(self.window_s),
                    timeout_s=self.window_s + context.settings.device_timeout_s,
                )
                if result.n_rejected == 0:
                    state = robot.wait_state_after(
                        before, timeout_s=context.settings.device_timeout_s
                    )
                    return (
                        chain.measured(result.pose()),
                        chain.reported(state.T_base_flange.to_pose()),
                    )
                reason = "samples of the window were not ok"
            except BeamBroken as exc:
                reason = exc.reason
            sample = tracker.latest()
            if sample is None or sample.status in UNSEEN_WHERE_IT_STANDS:
                break
            try:
                tracker.wait_ok(context.settings.reacquire_timeout_s)
            except (BeamBroken, DeviceDeadline):
                break
            context.sleep(self.settle_s)
        context.note(
            "the approach goes through the robot's model: the tracker does not see the "
            f"reflector where the robot stands ({reason})",
            self.task_index,
        )
        return None

    def iterate(self) -> Iteration:
        """Measure, step the law, journal and publish; command S while the loop runs.

        Raises `LoopError` with the loop's reason when it ends without converging.
        """
        context, robot = self.context, self.context.clients.robot
        if self._t0 is None:
            self._t0 = context.clock.now()
        before = robot.state().seq
        measurement = measure_reflector(
            context, self.task_index, settle_s=self.settle_s, window_s=self.window_s
        )
        # R: a report published after the motion ended and the window was taken.
        state = robot.wait_state_after(before, timeout_s=context.settings.device_timeout_s)
        started = time.perf_counter()
        chain = self.chain
        measured = chain.measured(measurement.T_world_reflector)
        reported = chain.reported(state.T_base_flange.to_pose())
        self._paused_s += measurement.paused_s  # a beam break pauses the loop's clock
        elapsed_s = context.clock.now() - self._t0 - self._paused_s
        uncertainty = point_uncertainty(
            context.tracker_model, measurement.T_world_reflector, chain.T_reflector_P, self.window_s
        )
        iteration = self.loop.update(measured, reported, elapsed_s, uncertainty)
        command = chain.command(iteration.steer) if iteration.steer is not None else None
        computed = time.perf_counter()
        context.store.record_iteration(
            context.run_id, self.task_index, iteration, measured=measured, reported=reported
        )
        config = self.loop.config
        context.events.publish(
            CompensationIteration(
                t_s=context.events.now(),
                run_id=context.run_id,
                task_id=context.task_id(self.task_index),
                task_index=self.task_index,
                point=chain.point,
                iteration=iteration.index,
                B=self._B,
                L=PoseModel.from_pose(measured),
                R=PoseModel.from_pose(reported),
                # the step that ends the loop commands nothing: the robot stays at R
                S=PoseModel.from_pose(iteration.steer if iteration.steer is not None else reported),
                V=PoseModel.from_pose(iteration.error),
                eps_p_m=iteration.position_error_m,
                eps_r_rad=iteration.rotation_error_rad,
                within_tolerance=iteration.status is LoopStatus.CONVERGED,
                status=iteration.status.value,
                tolerance_position_m=config.position_tolerance_m,
                tolerance_rotation_rad=config.rotation_tolerance_rad,
                uncertainty_position_m=uncertainty.position_m,
                uncertainty_rotation_rad=uncertainty.rotation_rad,
                decision_rule=config.decision_rule,
            )
        )
        context.timings.record(self.task_index, computed - started, time.perf_counter() - started)
        self.last_measurement = measurement
        if command is not None:
            context.check()
            assert iteration.steer is not None
            guard_carried_module(
                context,
                chain,
                iteration.steer,
                "the loop's correction",
                measured=measured,
                reported=reported,
            )
            robot.move_l(
                command, speed_mps=self.speed_mps, timeout_s=context.settings.motion_timeout_s
            )
        elif iteration.status is not LoopStatus.CONVERGED:
            raise LoopError(iteration.reason, code=iteration.status.value)
        return iteration
