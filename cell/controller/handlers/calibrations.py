"""The calibrations of thesis 6.2-6.4 and of the reflector's adapter, as tasks.

Each handler measures with the tracker (the ball prism on surfaces, the 6DOF reflector on a
Capto), fits with `cell.calibration`, and saves one relation in the store with the fit's
RMS residual and its expanded uncertainty U (k = 2, `cell.controller.probing.expanded`:
the fit's covariance scaled by its own σ₀², plus the tracker's distance-meter offset of
each extra acquisition and the uncertainty of the relations it rests on). The task fails,
and saves nothing, when the fit's RMS exceeds ``max-rms``. In simulation the report adds
the calibration's true error (``truth_residual``), against the simulation's truth.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from cell.calibration import CalibrationError, fit_bushing, fit_drill_frame
from cell.calibration.adapter import CAPTO_C6, fit_reflector_adapter
from cell.controller.chain import Need, reflector_capto_name
from cell.controller.context import PlantState
from cell.controller.errors import ControllerError, PlantError
from cell.controller.handlers.base import ControllerHandler, mount_of, residual_of
from cell.controller.handlers.dock import dock_and_clamp, unload_soft_servo
from cell.controller.measure import measure_reflector
from cell.controller.motion import move_point, move_point_by
from cell.controller.probing import (
    ADM_SIGMA_M,
    ROTATION_SIGMA_RAD,
    BallPoint,
    expanded,
    mount_reflector,
    point_sigma_m,
    probe_points,
    reflector_on,
    window_sigmas,
)
from cell.geometry import Pose, pose_error
from cell.report import Residual
from cell.store import SavedPose
from cell.tasks.calibrations import (
    CalibrateAdapterTask,
    CalibrateBushingTask,
    CalibrateChuckTask,
    CalibrateFrameTask,
)

__all__ = [
    "CalibrateAdapterHandler",
    "CalibrateBushingHandler",
    "CalibrateChuckHandler",
    "CalibrateFrameHandler",
    "plate_points",
]

TWO_ACQUISITIONS_M = math.sqrt(2.0) * ADM_SIGMA_M
"""A relation between two targets acquired apart carries both distance-meter offsets."""

BUSHING_FRONT_RADIUS_M = 7.5e-3
BUSHING_SLEEVE_Z_M = (-0.015, -0.045)
BUSHING_SLEEVE_SPREAD_RAD = math.radians(70.0)
"""Where the ball goes on the drill's bushing (its nominal geometry, thesis fig. 6.2): a
ring on the face, and two rows on the sleeve on the side that faces the tracker."""


def _half(u: Residual | dict[str, float] | None) -> tuple[float, float]:
    """1σ (position, rotation) from a stated U (k = 2); zero when none was stated."""
    if u is None:
        return 0.0, 0.0
    values = u.model_dump() if isinstance(u, Residual) else u
    return values["position_m"] / 2.0, values["rotation_rad"] / 2.0


def relation_sigma(saved: tuple[SavedPose, ...]) -> tuple[float, float]:
    """1σ of a calibrated relation from its stored U (k = 2)."""
    if len(saved) != 1:
        return 0.0, 0.0
    return _half(saved[0].detail.get("uncertainty_k2"))


def _spread(count: int, low: float, high: float) -> list[float]:
    if count == 1:
        return [(low + high) / 2.0]
    return [float(x) for x in np.linspace(low, high, count)]


def _opposite_pairs(count: int) -> list[float]:
    """Angles around a ring, each followed by the one opposite: the tracker's slow drift
    (its floor vibration, most of it below 1 Hz) then shifts both ends of a diameter alike
    instead of tilting the plane the points fit."""
    half = math.ceil(count / 2)
    angles = []
    for k in range(half):
        a = math.pi * k / half
        angles += [a, a + math.pi]
    return angles[:count]


def plate_points(
    frame_id: str, size: tuple[float, float], thickness: float, top: int, front: int, upper: int
) -> tuple[list[BallPoint], list[BallPoint], list[BallPoint]]:
    """Ball points on the plate's top, front (x = 0) and upper (y = 0) faces (thesis fig. 6.4),
    spread over the nominal plate and clear of its edges."""
    sx, sy = size
    margin = min(0.015, sx / 6.0, sy / 6.0)
    columns = max(2, math.ceil(math.sqrt(top * sx / sy)))
    rows = max(2, math.ceil(top / columns))
    grid = [
        (x, y)
        for y in _spread(rows, margin, sy - margin)
        for x in _spread(columns, margin, sx - margin)
    ]
    picks = sorted({round(k) for k in np.linspace(0, len(grid) - 1, top)})  # spread over it
    tops = [BallPoint(frame_id, "top", *grid[k]) for k in picks]
    fronts = [
        BallPoint(frame_id, "front", y, thickness / 2) for y in _spread(front, margin, sy - margin)
    ]
    uppers = [
        BallPoint(frame_id, "upper", x, thickness / 2) for x in _spread(upper, margin, sx - margin)
    ]
    return tops, fronts, uppers


class _Calibration(ControllerHandler[Any]):
    """Saving a calibrated relation, the same way for each."""

    def save(
        self,
        name: str,
        pose: Pose,
        *,
        rms: Residual,
        uncertainty: Residual,
        detail: dict[str, Any],
    ) -> SavedPose:
        ctx = self.ctx
        saved = ctx.store.save_calibration(
            name,
            pose,
            residual_position_m=rms.position_m,
            residual_rotation_rad=rms.rotation_rad,
            run_id=ctx.run_id,
            task_index=self.index,
            detail=detail | {"uncertainty_k2": uncertainty.model_dump()},
        )
        ctx.saved(self.index, saved)
        self.saved.append(name)
        self.residual, self.uncertainty_k2 = rms, uncertainty
        self.feedback_message = (
            f"{name}: RMS {rms.position_m * 1e6:.1f} µm, U(k=2) {uncertainty.position_m * 1e6:.0f} "
            f"µm / {uncertainty.rotation_rad * 1e6:.0f} µrad"
        )
        return saved

    def check_rms(self, rms_m: float, limit_m: float, what: str) -> None:
        if rms_m > limit_m:
            raise ControllerError(
                f"{self.task.label}: the {what} fit's RMS residual {rms_m * 1e6:.1f} µm exceeds "
                f"max-rms {limit_m * 1e6:.0f} µm: a ball point was off its surface, or the "
                "part moved while probing; nothing was saved",
                code="calibration",
            )

    def true_error(self, estimated: Pose, reference_body: str, body: str) -> None:
        """Simulation: the estimate against the truth of T_<reference_body>_<body>."""
        truth = self.ctx.truth
        if truth is None:
            return
        try:
            true = truth.pose(reference_body).inv() @ truth.pose(body)
        except Exception:  # truth only labels the report
            return
        error = pose_error(true, estimated)
        self.truth_residual = residual_of(error.position_m, error.rotation_rad)


class CalibrateAdapterHandler(_Calibration):
    """T_capto_reflector: face and flats of a fixed Capto with the ball, the reflector on it
    (`cell.calibration.adapter`). Only index 0 is measured: the elbow adapter faces 120°
    away from the tracker at the Capto's other two indexes."""

    task: CalibrateAdapterTask

    def prepare(self) -> None:
        self.ctx.relations.get("T_capto_reflector")

    def calibrates(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_reflector")]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        target = task.target
        if ctx.plant.reflector_on == target:
            raise ControllerError(
                f"{task.label} probes the face of {target}'s Capto, but the reflector is on it: "
                "a message must move it elsewhere first",
                code="reflector",
            )
        with ctx.relations.quiet():  # the start of the fit
            start = ctx.relations.get("T_capto_reflector")
        capto = CAPTO_C6
        angles = _opposite_pairs(task.face_points)
        face = [
            BallPoint(
                target, "face", task.face_radius_m * math.cos(a), task.face_radius_m * math.sin(a)
            )
            for a in angles
        ]
        along = 0.9 * capto.flat_half_length_m  # the turn about the axis: from the ends
        height = 0.5 * capto.flat_height_m
        timing = {"settle_s": task.point_settle_s, "window_s": task.point_window_s}
        face_xyz = probe_points(ctx, self.index, f"the face of {target}'s Capto", face, **timing)
        yield
        flats = {}
        for j in range(3):
            points = [
                BallPoint(target, f"flat{j}", u, height)
                for u in _spread(task.flat_points, -along, along)
            ]
            flats[j] = probe_points(
                ctx, self.index, f"flat {j} of {target}'s Capto", points, **timing
            )
            yield
        mount_reflector(
            ctx,
            self.index,
            target,
            f"Mount the 6DOF reflector on the Capto of {target}, at its first index",
        )
        measurement = reflector_on(ctx, self.index, settle_s=task.settle_s, window_s=task.window_s)
        yield
        sigma = point_sigma_m(measurement.T_world_reflector.position)
        try:
            fit = fit_reflector_adapter(
                [(0, measurement.T_world_reflector)],
                face_xyz,
                flats,
                initial_adapter=start.pose,
                capto=capto,
                sigma_position_m=sigma,
                sigma_rotation_rad=ROTATION_SIGMA_RAD,
                sigma_point_m=sigma,
            )
        except CalibrationError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        set_rms = np.array([fit.rms_by_set_m["face"], fit.rms_by_set_m["flats"]])
        rms_m = float(np.sqrt(np.mean(set_rms**2)))
        self.check_rms(rms_m, task.max_rms_m, "adapter")
        std_p, std_r = fit.adapter_std()
        uncertainty = expanded([*std_p, TWO_ACQUISITIONS_M], list(std_r))
        stats = fit.statistics
        self.save(
            "T_capto_reflector",
            fit.T_capto_reflector,
            rms=residual_of(rms_m, stats.rms_rotation_rad or 0.0),
            uncertainty=uncertainty,
            detail={
                "method": "the Capto's face and flats with the ball, the reflector at index 0",
                "capto": target,
                "points": len(face_xyz) + sum(len(p) for p in flats.values()),
                "variance_factor": stats.variance_factor,
                "replaced": start.source,
                "change_position_m": pose_error(start.pose, fit.T_capto_reflector).position_m,
                "change_rotation_rad": pose_error(start.pose, fit.T_capto_reflector).rotation_rad,
            },
        )
        self.true_error(fit.T_capto_reflector, f"{target}.capto", "reflector")


class CalibrateFrameHandler(_Calibration):
    """T_capto_frame (thesis 6.3): the plate's faces with the ball (eqs. 6.15-6.18), the
    reflector on the frame's Capto through the adapter, then eq. 6.14."""

    task: CalibrateFrameTask

    def prepare(self) -> None:
        frame = self.ctx.relations.cell.drill_frame
        if frame is None or frame.id != self.task.frame:
            raise ControllerError(f"the cell has no drill frame {self.task.frame!r}")
        self.ctx.relations.get("T_capto_reflector")

    def needs(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_reflector")]

    def calibrates(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_frame", frame=self.task.frame)]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        if ctx.plant.reflector_on != task.frame:
            raise ControllerError(
                f"{task.label} measures the Capto of {task.frame} with the reflector, but it is "
                f"on {ctx.plant.reflector_on or 'nothing'}: a message must mount it there first",
                code="reflector",
            )
        spec = ctx.relations.cell.drill_frame
        assert spec is not None
        tops, fronts, uppers = plate_points(
            task.frame,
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
        measurement = reflector_on(ctx, self.index, settle_s=task.settle_s, window_s=task.window_s)
        yield
        try:
            fit = fit_drill_frame(*sets)
        except CalibrationError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        self.check_rms(fit.statistics.rms_position_m, task.max_rms_m, "drill frame")
        adapter = ctx.relations.get("T_capto_reflector")
        T_world_capto = measurement.T_world_reflector @ adapter.pose.inv()
        T_capto_frame = T_world_capto.inv() @ fit.T_world_frame  # thesis eq. 6.14
        std = fit.statistics.parameter_std
        adapter_p, adapter_r = relation_sigma(adapter.saved)
        lever = float(np.linalg.norm(fit.T_world_frame.position - T_world_capto.position))
        window_p, window_r = window_sigmas(T_world_capto.position, lever)
        uncertainty = expanded(
            [std["x"], std["y"], std["z"], adapter_p, TWO_ACQUISITIONS_M, *window_p],
            [std["rx"], std["ry"], std["rz"], adapter_r, *window_r],
        )
        self.save(
            "T_capto_frame",
            T_capto_frame,
            rms=residual_of(fit.statistics.rms_position_m, 0.0),
            uncertainty=uncertainty,
            detail={
                "method": "thesis 6.3, eqs. 6.14-6.18",
                "frame": task.frame,
                "points": sum(len(s) for s in sets),
                "rms_by_set_m": fit.rms_by_set_m,
                "variance_factor": fit.statistics.variance_factor,
                "T_capto_reflector": adapter.source,
            },
        )
        self.true_error(T_capto_frame, f"{task.frame}.capto", task.frame)


class CalibrateBushingHandler(_Calibration):
    """T_reflector_bushing (thesis 6.2): the robot presents the bushing, the ball goes into its
    tip hole, on its face and on its sleeve (eqs. 6.10-6.13), the reflector on ``mount`` is
    measured, and T_reflector_bushing = T_world_reflector⁻¹ · T_world_bushing (eq. 6.9).
    The bushing's turn about its own axis is not determined by the ball (thesis 6.2.1): it
    is kept as the nominal chain has it."""

    task: CalibrateBushingTask

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def calibrates(self, plant: PlantState) -> list[Need]:
        return [Need("T_reflector_bushing", mount=self.task.mount, depth_m=self.task.depth_m)]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        if ctx.plant.reflector_on != task.mount:
            raise ControllerError(
                f"{task.label} measures the reflector on {task.mount}, but it is on "
                f"{ctx.plant.reflector_on or 'nothing'}: a message must mount it there first",
                code="reflector",
            )
        if ctx.plant.tool == "none":
            raise ControllerError(
                f"{task.label} needs the drill in the chuck, but a message removed it",
                code="tool",
            )
        with ctx.relations.quiet():  # where to present it, and the bushing's turn: nominal
            chain = ctx.relations.chain("bushing", task.mount, depth_m=None)
            nominal = ctx.relations.reflector_bushing(task.mount)
        if task.pose is not None or task.at is not None:
            target = task.pose.to_pose() if task.pose is not None else ctx.location(task.at)[0]  # type: ignore[arg-type]
            move_point(ctx, chain, target, speed_mps=task.speed_mps)
            yield
        here = chain.reported(ctx.clients.robot.state().T_base_flange.to_pose())
        to_tracker = here.rotation_matrix.T @ -here.position
        facing = math.atan2(to_tracker[1], to_tracker[0])
        half = task.sleeve_points // 2
        sleeve = [
            BallPoint("bushing", "sleeve", a, z)
            for z, count in zip(BUSHING_SLEEVE_Z_M, (task.sleeve_points - half, half), strict=True)
            for a in _spread(
                count, facing - BUSHING_SLEEVE_SPREAD_RAD, facing + BUSHING_SLEEVE_SPREAD_RAD
            )
        ]
        ring = _opposite_pairs(task.front_points)
        front = [
            BallPoint(
                "bushing",
                "front",
                BUSHING_FRONT_RADIUS_M * math.cos(a),
                BUSHING_FRONT_RADIUS_M * math.sin(a),
            )
            for a in ring
        ]
        tip = [BallPoint("bushing", "tip")] * task.tip_points
        timing = {"settle_s": task.point_settle_s, "window_s": task.point_window_s}
        sets = []
        for what, points in (
            ("the bushing's tip hole (re-seat the ball each time)", tip),
            ("the bushing's face", front),
            ("the bushing's sleeve", sleeve),
        ):
            sets.append(probe_points(ctx, self.index, what, points, **timing))
            yield
        measurement = reflector_on(ctx, self.index, settle_s=task.settle_s, window_s=task.window_s)
        yield
        x_reference = (measurement.T_world_reflector @ nominal.pose).rotation_matrix[:, 0]
        try:
            fit = fit_bushing(*sets, x_reference_world=x_reference)
        except CalibrationError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        self.check_rms(fit.statistics.rms_position_m, task.max_rms_m, "bushing")
        T_reflector_bushing = measurement.T_world_reflector.inv() @ fit.T_world_bushing  # 6.9
        std = fit.statistics.parameter_std
        lever = float(np.linalg.norm(T_reflector_bushing.position))
        window_p, window_r = window_sigmas(measurement.T_world_reflector.position, lever)
        uncertainty = expanded(
            [std["origin.x"], std["origin.y"], std["origin.z"], TWO_ACQUISITIONS_M, *window_p],
            [std["tilt.x"], std["tilt.y"], *window_r[:2]],  # the turn about the axis is kept
        )
        self.save(
            "T_reflector_bushing",
            T_reflector_bushing,
            rms=residual_of(fit.statistics.rms_position_m, 0.0),
            uncertainty=uncertainty,
            detail={
                "method": "thesis 6.2, eqs. 6.9-6.13",
                "mount": task.mount,
                "depth_m": task.depth_m,
                "sink_depth_m": fit.sink_depth_m,
                "sleeve_radius_m": fit.sleeve_radius_m,
                "points": sum(len(s) for s in sets),
                "rms_by_set_m": fit.rms_by_set_m,
                "variance_factor": fit.statistics.variance_factor,
                "replaced": nominal.source,
            },
        )
        truth = ctx.truth
        if truth is not None:
            try:
                true = truth.pose("reflector").inv() @ truth.pose("bushing")
            except Exception:
                return
            z_true, z_est = true.rotation_matrix[:, 2], T_reflector_bushing.rotation_matrix[:, 2]
            tilt = math.acos(max(-1.0, min(1.0, float(z_true @ z_est))))
            gap = float(np.linalg.norm(true.position - T_reflector_bushing.position))
            self.truth_residual = residual_of(gap, tilt)  # the origin and the axis: determined


class CalibrateChuckHandler(_Calibration):
    """T_c2_capto (thesis 6.4, eq. 6.19) with the module unmoved; see `CalibrateChuckTask`."""

    task: CalibrateChuckTask

    def prepare(self) -> None:
        self.ctx.relations.world_base()
        self.ctx.relations.get("T_capto_reflector")

    def needs(self, plant: PlantState) -> list[Need]:
        return [Need("T_capto_reflector")]

    def calibrates(self, plant: PlantState) -> list[Need]:
        return [Need(reflector_capto_name(mount_of(plant)))]

    def steps(self) -> Iterator[None]:
        if self.task.method == "chuck":
            yield from self._in_the_chuck()
        else:
            yield from self._docked()

    def _in_the_chuck(self) -> Iterator[None]:
        """The reflector on c2, then its adapter's Capto clamped in the chuck: eq. 6.19 with
        the adapter's own Capto as the "ext", the robot standing still."""
        task, ctx = self.task, self.ctx
        mount = ctx.reflector_mount(task.label)
        on_mount = reflector_on(
            ctx, self.index, settle_s=task.probe_settle_s, window_s=task.probe_window_s
        )
        true_mount = self._true("reflector")
        yield
        mount_reflector(
            ctx,
            self.index,
            "chuck",
            f"Move the 6DOF reflector from {mount} into the robot's closed, empty chuck",
        )
        in_chuck = reflector_on(
            ctx, self.index, settle_s=task.probe_settle_s, window_s=task.probe_window_s
        )
        true_seat = self._true("chuck.capto")
        yield
        mount_reflector(
            ctx, self.index, mount, f"Move the 6DOF reflector from the chuck back to {mount}"
        )
        adapter = ctx.relations.get("T_capto_reflector")
        T_c2_capto = (
            on_mount.T_world_reflector.inv() @ in_chuck.T_world_reflector @ adapter.pose.inv()
        )
        self._save(
            mount,
            T_c2_capto,
            (on_mount, in_chuck),
            adapter,
            {"method": "thesis eq. 6.19 with the reflector's adapter clamped in the chuck"},
        )
        if true_mount is not None and true_seat is not None:
            error = pose_error(true_mount.inv() @ true_seat, T_c2_capto)
            self.truth_residual = residual_of(error.position_m, error.rotation_rad)
        yield

    def _save(
        self,
        mount: str,
        T_c2_capto: Pose,
        measurements: tuple[Any, Any],
        adapter: Any,
        detail: dict[str, Any],
    ) -> None:
        first, second = measurements
        adapter_p, adapter_r = relation_sigma(adapter.saved)
        spread = [first.std_position_m, second.std_position_m]
        turns = [first.std_rotation_rad, second.std_rotation_rad]
        lever = float(np.linalg.norm(T_c2_capto.position))
        window_p, window_r = window_sigmas(first.T_world_reflector.position, lever)
        uncertainty = expanded(
            [*window_p, *window_p, adapter_p, TWO_ACQUISITIONS_M],
            [*window_r, *window_r, adapter_r],
        )
        self.save(
            reflector_capto_name(mount),
            T_c2_capto,
            rms=residual_of(math.hypot(*spread), math.hypot(*turns)),
            uncertainty=uncertainty,
            detail=detail | {"mount": mount, "T_capto_reflector": adapter.source},
        )

    def _true(self, body: str) -> Pose | None:
        truth = self.ctx.truth
        if truth is None:
            return None
        try:
            return truth.pose(body)
        except Exception:  # truth only labels the report
            return None

    def _docked(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc, settings = ctx.clients.plc, ctx.settings
        assert task.at is not None
        assert task.module is not None
        T_world_capto, where = ctx.location(task.at)
        mount = ctx.reflector_mount(task.label)
        with ctx.relations.quiet():  # the alignment: nominal, or an earlier calibration
            chain = ctx.chain("capto", task.label)
        soft = task.soft_servo if task.soft_servo is not None else settings.soft_servo_docking
        true_before = self._true_capto()
        try:
            yield from dock_and_clamp(self, task, T_world_capto, chain, soft=soft)
            docked = measure_reflector(
                ctx, self.index, settle_s=task.settle_s, window_s=ctx.window(task)
            )
            true_seat = self._true_seat()
            if soft:
                unload_soft_servo(ctx, task.approach_speed_mps)
            plc.release_chuck()
            plc.wait_input(f"docked.{task.module}", False, timeout_s=settings.plant_timeout_s)
            ctx.plant.docked = None
            ctx.sleep(settings.chuck_open_s)
        finally:
            if soft:
                ctx.clients.robot.soft_servo(False)
        yield
        move_point_by(
            ctx, chain, Pose.from_translation([0.0, 0.0, task.retreat_m]), speed_mps=task.speed_mps
        )
        plc.clamp_chuck()  # de-energised: the empty chuck closes
        yield
        mount_reflector(
            ctx,
            self.index,
            task.module,
            f"Move the 6DOF reflector from {mount} to the Capto of {task.module}",
        )
        after = reflector_on(
            ctx, self.index, settle_s=task.probe_settle_s, window_s=task.probe_window_s
        )
        yield
        adapter = ctx.relations.get("T_capto_reflector")
        T_world_capto_after = after.T_world_reflector @ adapter.pose.inv()
        shift = pose_error(T_world_capto, T_world_capto_after)
        if shift.position_m > task.max_module_shift_m:
            raise PlantError(
                f"{task.label}: {task.module} was {shift.position_m * 1e6:.0f} µm / "
                f"{shift.rotation_rad * 1e6:.0f} µrad from its probe {task.at} after the "
                f"calibration docking, more than max-module-shift "
                f"{task.max_module_shift_m * 1e6:.0f} µm: the docking moved it, so eq. 6.19 "
                "does not hold; nothing was saved (clamp under soft servo, or check the brake)",
                code="module_moved",
            )
        T_c2_capto = docked.T_world_reflector.inv() @ T_world_capto_after  # thesis eq. 6.19
        name = reflector_capto_name(mount)
        self._save(
            mount,
            T_c2_capto,
            (docked, after),
            adapter,
            {
                "method": "thesis 6.4, eq. 6.19, the module re-probed after the release",
                "module": task.module,
                "probe": f"{task.at} ({where})",
                "soft_servo": soft,
                "module_shift_position_m": shift.position_m,
                "module_shift_rotation_rad": shift.rotation_rad,
                "alignment": chain.sources.get(name, ""),
            },
        )
        if true_seat is not None:
            error = pose_error(true_seat, T_c2_capto)
            self.truth_residual = residual_of(error.position_m, error.rotation_rad)
        true_after = self._true_capto()
        if true_before is not None and true_after is not None:
            moved = pose_error(true_before, true_after)
            ctx.note(
                f"simulation truth: the calibration docking moved {task.module} by "
                f"{moved.position_m * 1e6:.2f} µm / {moved.rotation_rad * 1e6:.2f} µrad",
                self.index,
            )

    def _true_capto(self) -> Pose | None:
        return self._true(f"{self.task.module}.capto")

    def _true_seat(self) -> Pose | None:
        """Simulation: the true T_reflector_seat while docked (what eq. 6.19 estimates)."""
        reflector, seat = self._true("reflector"), self._true("chuck.capto")
        return None if reflector is None or seat is None else reflector.inv() @ seat
