"""``dock``: stand-off, compensated alignment, straight in along the capto axis, clamp, and the
chuck's relation measured by eq. 6.19 (fig. 8.6b-c)."""

from __future__ import annotations

import math
from collections.abc import Iterator

from cell.controller.chain import reflector_capto_name
from cell.controller.context import ControllerContext, truth_body
from cell.controller.handlers.base import ControllerHandler
from cell.controller.handlers.compensated import compensated
from cell.controller.measure import measure_reflector
from cell.controller.motion import move_point_by
from cell.geometry import Pose, pose_error
from cell.tasks.core import DockTask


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
    4. Eq. 6.19: with the reflector on c2 measured now and the module's capto as probed,
       T_c2_capto = T_world_c2⁻¹ · T_world_capto, saved with its spread and its difference
       from the chain it replaces. Every later task that controls the clamped capto (an
       adjust, the drill's bushing) uses it. The set-point then moves under the soft axes'
       load and soft servo ends.
    """

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc, settings = ctx.clients.plc, ctx.settings
        T_world_capto, where = ctx.location(task.at)
        chain = ctx.chain("capto", task.label)
        standoff = T_world_capto @ Pose.from_translation([0.0, 0.0, task.standoff_m])
        plc.release_chuck()
        ctx.sleep(settings.chuck_open_s)
        yield
        back = Pose.from_translation([0.0, 0.0, settings.approach_clearance_m])
        yield from compensated(
            self, standoff, chain, speed_mps=task.speed_mps, truth=truth_body("capto"), via=back
        )
        move_point_by(
            ctx,
            chain,
            Pose.from_translation([0.0, 0.0, -task.standoff_m]),
            speed_mps=task.approach_speed_mps,
        )
        yield
        robot, soft = ctx.clients.robot, settings.soft_servo_docking
        if soft:
            robot.soft_servo(True)
        try:
            plc.clamp_chuck()
            plc.wait_input(f"docked.{task.module}", True, timeout_s=settings.plant_timeout_s)
            plc.wait_input("chuck_clamped", True, timeout_s=settings.plant_timeout_s)
            ctx.plant.docked = task.module
            yield
            measurement = measure_reflector(
                ctx, self.index, settle_s=task.settle_s, window_s=ctx.window(task)
            )
            if soft:
                unload_soft_servo(ctx, task.approach_speed_mps)
        finally:
            if soft:
                robot.soft_servo(False)
        T_c2_capto = measurement.T_world_reflector.inv() @ T_world_capto  # thesis eq. 6.19
        replaced = pose_error(chain.T_reflector_P, T_c2_capto)
        probe = ctx.store.latest_location(task.at)
        probe_p = probe.residual_position_m if probe and probe.residual_position_m else 0.0
        probe_r = probe.residual_rotation_rad if probe and probe.residual_rotation_rad else 0.0
        name = reflector_capto_name(chain.mount)
        saved = ctx.store.save_calibration(
            name,
            T_c2_capto,
            residual_position_m=math.hypot(measurement.std_position_m, probe_p),
            residual_rotation_rad=math.hypot(measurement.std_rotation_rad, probe_r),
            run_id=ctx.run_id,
            task_index=self.index,
            detail={
                "method": "thesis eq. 6.19",
                "module": task.module,
                "mount": chain.mount,
                "capto": f"{task.at} ({where})",
                "n": measurement.n,
                "replaced": chain.sources.get(name, ""),
                "change_position_m": replaced.position_m,
                "change_rotation_rad": replaced.rotation_rad,
            },
        )
        ctx.saved(self.index, saved, subject=task.module)
        self.saved.append(name)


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
