"""``verify``: the final state measured after the process step (see `cell.tasks.verify`)."""

from __future__ import annotations

import math
from collections.abc import Iterator

from cell.calibration import CalibrationError, fit_drill_frame
from cell.controller.chain import Need
from cell.controller.context import PlantState
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler, residual_of
from cell.controller.handlers.calibrations import plate_points
from cell.controller.probing import BallPoint, probe_points, reflector_on
from cell.geometry import Pose, pose_error
from cell.report import Residual, VerifiedItem
from cell.tasks.verify import VerifyTask
from cell.uncertainty import PointUncertainty, point_uncertainty


class VerifyHandler(ControllerHandler[VerifyTask]):
    """Measures a released module through the reflector on its Capto, or drilled holes with
    the ball prism in the plate's own datum frame; fails out of tolerance (measured)."""

    def prepare(self) -> None:
        if self.task.module is not None:
            self.ctx.relations.get("T_capto_reflector")

    def needs(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_reflector")] if self.task.module is not None else []

    def _within(self, u: PointUncertainty, error_p: float, error_r: float | None = None) -> bool:
        """The task's decision rule: ε ≤ a, or guarded ε + U(P) ≤ a (ISO 14253-1); a hole's
        has no rotation (``error_r`` None)."""
        task = self.task
        guarded = task.decision_rule == "guarded"
        u_p = u.position_m if guarded else 0.0
        if error_p + u_p > task.position_tolerance_m:
            return False
        if error_r is None:
            return True
        u_r = (u.rotation_rad or 0.0) if guarded else 0.0
        return error_r + u_r <= task.rotation_tolerance_rad

    def steps(self) -> Iterator[None]:
        self.decision_rule = self.task.decision_rule
        if self.task.module is not None:
            yield from self._module()
        else:
            yield from self._holes()
        failed = [item for item in self.verified if not item.within_tolerance]
        if failed:
            tolerance = self.tolerance
            assert tolerance is not None
            worst = ", ".join(
                f"{item.name} {item.measured.position_m * 1e6:.1f} µm"
                + (
                    f" / {item.measured.rotation_rad * 1e6:.0f} µrad"
                    if self.task.module is not None
                    else ""
                )
                for item in failed
            )
            limit = f"{tolerance.position_m * 1e6:.0f} µm" + (
                f" / {tolerance.rotation_rad * 1e6:.0f} µrad"
                if self.task.module is not None
                else ""
            )
            rule = ""
            if self.task.decision_rule == "guarded" and self.uncertainty is not None:
                rule = f", guarded: ε + U(P) ≤ a, U(P) {self.uncertainty.position_m * 1e6:.1f} µm"
            raise ControllerError(
                f"{self.task.label}: measured out of tolerance: {worst} (tolerance {limit}{rule})",
                code="verification",
            )

    def _module(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        module, against = task.module, task.against
        assert module is not None
        assert against is not None
        if ctx.plant.docked == module:
            raise ControllerError(
                f"{task.label} measures {module} released, but it is docked: undock it first",
                code="module",
            )
        if ctx.plant.reflector_on != module:
            raise ControllerError(
                f"{task.label} measures {module} with the reflector on its Capto, but the "
                f"reflector is on {ctx.plant.reflector_on or 'nothing'}: a message must move it",
                code="reflector",
            )
        reference, _ = ctx.location(against)
        measurement = reflector_on(ctx, self.index, settle_s=task.settle_s, window_s=task.window_s)
        yield
        adapter = ctx.relations.get("T_capto_reflector")
        T_world_capto = measurement.T_world_reflector @ adapter.pose.inv()
        error = pose_error(reference, T_world_capto)
        self.residual = residual_of(error.position_m, error.rotation_rad)
        self.tolerance = residual_of(task.position_tolerance_m, task.rotation_tolerance_rad)
        self.truth_verified = ctx.truth_residual(reference, f"{module}.capto")
        self.uncertainty = point_uncertainty(  # U(P) at the capto, lever T_capto_reflector
            ctx.tracker_model, measurement.T_world_reflector, adapter.pose.inv(), task.window_s
        )
        within = self._within(self.uncertainty, error.position_m, error.rotation_rad)
        self.verified = [
            VerifiedItem(
                name=module,
                measured=self.residual,
                truth=self.truth_verified,
                within_tolerance=within,
            )
        ]
        self.feedback_message = (
            f"{module} released: {error.position_m * 1e6:.1f} µm / "
            f"{error.rotation_rad * 1e6:.0f} µrad from {against}"
        )

    def _holes(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        frame_id = task.frame
        assert frame_id is not None
        references = ctx.sequence.references.drill_frame(frame_id)
        spec = ctx.relations.cell.drill_frame
        if references is None or spec is None or spec.id != frame_id:
            raise ControllerError(f"{task.label}: no drill frame {frame_id!r} here")
        tops, fronts, uppers = plate_points(
            frame_id,
            spec.plate_size_m,
            spec.plate_thickness_m,
            task.top_points,
            task.front_points,
            task.upper_points,
        )
        timing = {"settle_s": task.point_settle_s, "window_s": task.point_window_s}
        sets = []
        for what, points in (("top", tops), ("front side", fronts), ("upper side", uppers)):
            sets.append(probe_points(ctx, self.index, f"the plate's {what}", points, **timing))
            yield
        try:
            T_world_frame = fit_drill_frame(*sets).T_world_frame  # the plate's datums, now
        except CalibrationError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        holes = [BallPoint(frame_id, "hole", hole=h) for h in task.holes]
        centres = probe_points(ctx, self.index, "each drilled hole's edge", holes, **timing)
        yield
        truth = {}
        if ctx.truth is not None:
            for record in ctx.truth.holes():
                if record.frame in (frame_id, "") and record.hole_id:
                    truth[record.hole_id] = record.position_error_m  # the last drilled wins
        items = []
        uncertainties = [  # U(P) of each hole's own ball point (3DOF, no lever)
            point_uncertainty(
                ctx.tracker_model,
                Pose.from_translation(centre),
                Pose.identity(),
                task.point_window_s,
            )
            for centre in centres
        ]
        self.uncertainty = max(uncertainties, key=lambda u: u.position_m)
        for hole_id, centre, u in zip(task.holes, centres, uncertainties, strict=True):
            hole = references.hole(hole_id)
            assert hole is not None
            local = T_world_frame.inv().apply(centre)
            planned = hole.pose.to_pose().position
            error = float(math.dist(local[:2], planned[:2]))
            true = truth.get(hole_id)
            items.append(
                VerifiedItem(
                    name=hole_id,
                    measured=Residual(position_m=error, rotation_rad=0.0),
                    truth=None if true is None else Residual(position_m=true, rotation_rad=0.0),
                    within_tolerance=self._within(u, error),
                )
            )
        self.verified = items
        worst = max(items, key=lambda i: i.measured.position_m)
        self.residual = worst.measured
        self.tolerance = Residual(position_m=task.position_tolerance_m, rotation_rad=0.0)
        truths = [i.truth.position_m for i in items if i.truth is not None]
        if truths:
            self.truth_verified = Residual(position_m=max(truths), rotation_rad=0.0)
        self.feedback_message = "holes: " + ", ".join(
            f"{i.name} {i.measured.position_m * 1e6:.0f} µm" for i in items
        )
