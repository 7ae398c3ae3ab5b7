"""``dock``: stand-off, compensated alignment, straight in along the capto axis, clamp, and the
chuck's relation measured by eq. 6.19 as a check (fig. 8.6b-c)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from cell.controller.chain import Need, PointChain, reflector_capto_name
from cell.controller.context import ControllerContext, PlantState, truth_body
from cell.controller.handlers.base import ControllerHandler, robot_needs
from cell.controller.handlers.compensated import compensated
from cell.controller.measure import measure_reflector
from cell.controller.motion import move_point_by
from cell.geometry import Pose, pose_error
from cell.tasks.calibrations import CalibrateChuckTask
from cell.tasks.core import DockTask


def dock_and_clamp(
    handler: ControllerHandler[Any],
    task: DockTask | CalibrateChuckTask,
    T_world_capto: Pose,
    chain: PointChain,
    *,
    soft: bool,
) -> Iterator[None]:
    """Open the chuck, align its capto at the stand-off with the loop, go straight in along
    the axis, and clamp (under soft servo if ``soft``; the caller turns it off): the PLC's
    sensors must confirm the module docked and the chuck clamped."""
    ctx = handler.ctx
    plc, settings = ctx.clients.plc, ctx.settings
    standoff = T_world_capto @ Pose.from_translation([0.0, 0.0, task.standoff_m])
    plc.release_chuck()
    ctx.sleep(settings.chuck_open_s)
    yield
    back = Pose.from_translation([0.0, 0.0, settings.approach_clearance_m])
    yield from compensated(
        handler, standoff, chain, speed_mps=task.speed_mps, truth=truth_body("capto"), via=back
    )
    move_point_by(
        ctx,
        chain,
        Pose.from_translation([0.0, 0.0, -task.standoff_m]),
        speed_mps=task.approach_speed_mps,
    )
    yield
    if soft:
        ctx.clients.robot.soft_servo(True)
    plc.clamp_chuck()
    plc.wait_input(f"docked.{task.module}", True, timeout_s=settings.plant_timeout_s)
    plc.wait_input("chuck_clamped", True, timeout_s=settings.plant_timeout_s)
    ctx.plant.docked = task.module
    yield


class DockHandler(ControllerHandler[DockTask]):
    """Docks the chuck with a module whose capto was probed (thesis 8.4, 9.2).

    1. The chuck opens (it is spring-clamped when de-energised).
    2. The chuck's capto point goes to the stand-off on the module's capto axis (arriving
       along the axis from ``approach_clearance_m`` further out), and the loop aligns it
       there to the task's tolerance.
    3. A straight MoveL along the axis brings it onto the module's capto (a relative
       motion, which the robot makes accurately); the chuck clamps under soft servo
       (``soft_servo_docking``), so that the robot, not the locked module, gives way to the
       misalignment left, and the PLC's sensors must confirm the module docked and the
       chuck clamped.
    4. Eq. 6.19 with the reflector on c2 measured now and the module's capto as probed:
       T_c2_capto = T_world_c2⁻¹ · T_world_capto. Whatever misalignment is left pushes the
       locked module (less under soft servo), and this figure carries the push; it is only
       a check. With ``calibrate-chuck``'s T_c2_capto in the store (measured with the module
       unmoved, thesis 6.4) the dock aligns with it, keeps it, and saves its own figure as
       ``T_c2_capto.docking`` beside it. Without one (``--allow-nominal``), the later tasks
       of this run use the figure, reported as nominal. The set-point then moves under the
       soft axes' load and soft servo ends.
    """

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def needs(self, plant: PlantState) -> list[Need]:
        return robot_needs(plant, "capto")

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        T_world_capto, where = ctx.location(task.at)
        chain = ctx.chain("capto", task.label)
        soft = ctx.settings.soft_servo_docking
        try:
            yield from dock_and_clamp(self, task, T_world_capto, chain, soft=soft)
            measurement = measure_reflector(
                ctx, self.index, settle_s=task.settle_s, window_s=ctx.window(task)
            )
            if soft:
                unload_soft_servo(ctx, task.approach_speed_mps)
        finally:
            if soft:
                ctx.clients.robot.soft_servo(False)
        T_c2_capto = measurement.T_world_reflector.inv() @ T_world_capto  # thesis eq. 6.19
        difference = pose_error(chain.T_reflector_P, T_c2_capto)
        probe = ctx.store.latest_location(task.at)
        probe_p = probe.residual_position_m if probe and probe.residual_position_m else 0.0
        probe_r = probe.residual_rotation_rad if probe and probe.residual_rotation_rad else 0.0
        name = reflector_capto_name(chain.mount)
        calibrated = ctx.store.latest_calibration(name)
        check = f"{name}.docking"
        saved = ctx.store.save_calibration(
            check,
            T_c2_capto,
            residual_position_m=math.hypot(measurement.std_position_m, probe_p),
            residual_rotation_rad=math.hypot(measurement.std_rotation_rad, probe_r),
            run_id=ctx.run_id,
            task_index=self.index,
            detail={
                "method": "thesis eq. 6.19 at a docking, against the probe (a check, not used)",
                "module": task.module,
                "mount": chain.mount,
                "capto": f"{task.at} ({where})",
                "n": measurement.n,
                "against": chain.sources.get(name, ""),
                "difference_position_m": difference.position_m,
                "difference_rotation_rad": difference.rotation_rad,
            },
        )
        ctx.saved(self.index, saved, subject=task.module)
        self.saved.append(check)
        against = "the calibration" if calibrated is not None else "the nominal chain"
        self.feedback_message = (
            f"eq. 6.19 at docking {difference.position_m * 1e6:.0f} µm / "
            f"{difference.rotation_rad * 1e6:.0f} µrad from {against}"
        )
        if calibrated is None:
            ctx.relations.measure_for_run(
                name,
                T_c2_capto,
                f"measured by eq. 6.19 at {task.label} of this run against the probe "
                f"{task.at} (not calibrated: the docking's push is in it)",
            )


UNLOAD_STEPS = 2


def unload_soft_servo(ctx: ControllerContext, speed_mps: float) -> None:
    """Take force off the soft servo before SoftDeact, which "shall not be done if there is a
    force between the robot and the work object" (thesis app. A): the encoders see where
    the load moved the soft axes, and a MoveL there puts the set-point under it. Each step
    leaves 1/(1 + K·C) of the force: against a locked hexapod, a third of it (its rotation
    is as stiff as the soft wrist); eq. 6.19 was measured before."""
    robot = ctx.clients.robot
    for _ in range(UNLOAD_STEPS):
        state = robot.wait_state_after(robot.state().seq, timeout_s=ctx.settings.device_timeout_s)
        robot.move_l(
            state.T_base_flange.to_pose(),
            speed_mps=speed_mps,
            timeout_s=ctx.settings.motion_timeout_s,
        )
