"""``calibrate``: co-optimise T_world_base and T_flange_reflector from generated poses (6.1.1).

Calibration is part of the operator program (thesis 9.2): the robot visits poses of the
reflector's mount point spread in position and orientation (`calibration_poses`), each
with an uncompensated MoveJ through the nominal model; at each it settles, the tracker
measures the reflector (a window mean) and the robot reports its flange. The pairs go to
`cell.calibration.co_optimise`, started from the nominal relations; both results are saved
with their RMS residuals, and the task fails if those exceed the task's limits.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

from cell.calibration import CalibrationError, co_optimise
from cell.controller.calibration_poses import CalibrationPoseError, calibration_poses
from cell.controller.chain import Need
from cell.controller.context import PlantState
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler, residual_of
from cell.controller.measure import measure_reflector
from cell.geometry import Pose, pose_error
from cell.robots import robot_model
from cell.tasks.core import CalibrateTask

SPEED_MPS = 0.25
"""MoveJ between calibration poses (RAPID v250)."""

ROBOT_SIGMA_POSITION_M = 3e-4
ROBOT_SIGMA_ROTATION_RAD = 6e-4
"""What one pair's residual is made of: the robot's unmodelled pose error (≈ 0.3 mm and
0.6 mrad over a 0.5 m work zone, thesis 5.1) dwarfs the tracker's. Only their ratio
weights the fit (`co_optimise`)."""


class CalibrateHandler(ControllerHandler[CalibrateTask]):
    def prepare(self) -> None:
        relations = self.ctx.relations
        relations.world_base()
        relations.flange_reflector(self.task.mount)

    def calibrates(self, plant: PlantState) -> list[Need]:
        return [Need("T_world_base"), Need("T_flange_reflector", mount=self.task.mount)]

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        if ctx.plant.reflector_on != task.mount:
            raise ControllerError(
                f"{task.label} calibrates the reflector on {task.mount}, but it is on "
                f"{ctx.plant.reflector_on or 'nothing'}: a message must mount it there first",
                code="reflector",
            )
        if task.pose is not None:
            centre = task.pose.to_pose()
        else:
            assert task.around is not None  # the task checks made sure
            centre, _ = ctx.location(task.around)
        relations = ctx.relations
        with relations.quiet():  # the start of the co-optimisation (thesis 6.1.1: x0)
            world_base = relations.world_base()
            flange_reflector = relations.flange_reflector(task.mount)
            flange_mount = relations.get(f"T_flange_{task.mount}")
        arm = robot_model(relations.cell.robot)
        try:
            poses = calibration_poses(
                centre,
                task.poses,
                spread_m=task.spread_m,
                tilt_rad=task.tilt_rad,
                seed=task.seed,
                T_world_base=world_base.pose,
                T_flange_mount=flange_mount.pose,
                T_mount_reflector=flange_mount.pose.inv() @ flange_reflector.pose,
                inverse=arm.inverse,
                q_min=arm.q_min,
                q_max=arm.q_max,
            )
        except CalibrationPoseError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        robot = ctx.clients.robot
        T_base_world, T_mount_flange = world_base.pose.inv(), flange_mount.pose.inv()
        flange: list[Pose] = []
        reflector: list[Pose] = []
        for i, pose in enumerate(poses):
            robot.move_j(
                T_base_world @ pose @ T_mount_flange,
                speed_mps=SPEED_MPS,
                timeout_s=ctx.settings.motion_timeout_s,
            )
            yield
            before = robot.state().seq
            measurement = measure_reflector(
                ctx, self.index, settle_s=task.settle_s, window_s=task.window_s
            )
            state = robot.wait_state_after(before, timeout_s=ctx.settings.device_timeout_s)
            flange.append(state.T_base_flange.to_pose())
            reflector.append(measurement.T_world_reflector)
            self.iterations = i + 1
            self.feedback_message = f"pose {i + 1} of {len(poses)} measured"
            yield
        try:
            fit = co_optimise(
                flange,
                reflector,
                initial=(world_base.pose, flange_reflector.pose),
                sigma_position_m=ROBOT_SIGMA_POSITION_M,
                sigma_rotation_rad=ROBOT_SIGMA_ROTATION_RAD,
            )
        except CalibrationError as exc:
            raise ControllerError(f"{task.label}: {exc}", code="calibration") from exc
        stats = fit.statistics
        rms_p, rms_r = stats.rms_position_m, stats.rms_rotation_rad or 0.0
        self.residual = residual_of(rms_p, rms_r)
        if rms_p > task.max_rms_position_m or rms_r > task.max_rms_rotation_rad:
            raise ControllerError(
                f"{task.label}: RMS residual {rms_p * 1e6:.0f} µm / {rms_r:.2e} rad exceeds "
                f"the limits {task.max_rms_position_m * 1e6:.0f} µm / "
                f"{task.max_rms_rotation_rad:.2e} rad; the robot moved while measuring, or the "
                "reflector is loose; nothing was saved",
                code="calibration",
            )
        common = {
            "method": "co-optimisation, thesis 6.1.1",
            "mount": task.mount,
            "poses": len(poses),
            "variance_factor": stats.variance_factor,
            "max_position_m": stats.max_position_m,
            "max_rotation_rad": stats.max_rotation_rad,
        }
        for name, pose, prior in (
            ("T_world_base", fit.T_world_base, world_base),
            ("T_flange_reflector", fit.T_flange_reflector, flange_reflector),
        ):
            change = pose_error(prior.pose, pose)
            prefix = f"{name}."
            saved = ctx.store.save_calibration(
                name,
                pose,
                residual_position_m=rms_p,
                residual_rotation_rad=rms_r,
                run_id=ctx.run_id,
                task_index=self.index,
                detail=common
                | {
                    "parameter_std": {
                        k.removeprefix(prefix): v
                        for k, v in stats.parameter_std.items()
                        if k.startswith(prefix)
                    },
                    "replaced": prior.source,
                    "change_position_m": change.position_m,
                    "change_rotation_rad": change.rotation_rad,
                },
            )
            ctx.saved(self.index, saved)
            self.saved.append(name)
        if ctx.truth is not None:
            self.truth_residual = ctx.truth_residual(fit.T_world_base, "base")
        self.feedback_message = (
            f"RMS {rms_p * 1e6:.0f} µm / {math.degrees(rms_r) * 3600:.0f}″ over {len(poses)} poses"
        )
