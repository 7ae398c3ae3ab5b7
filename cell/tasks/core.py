"""The core task types of thesis 8.4: calibrate, message, probe, move, adjust, dock, unlock,
lock, undock and drill; and the path of seed 002 (``polyline``, in `cell.tasks.polyline`).

Each model holds its parameters in SI with the thesis's defaults, and its `check`
states what must hold before it runs, so that a sequence that would dock into an
occupied chuck or release an unlocked module is refused before anything moves.
Frames follow docs/conventions.md. A module's capto frame has its z axis along
the interface, pointing out of the module: docking approaches along +z from a
stand-off and ends with the capto the chuck clamps being the module's.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Field

from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.tasks.calibrations import CALIBRATION_TASKS
from cell.tasks.checks import SequenceState
from cell.tasks.fields import (
    Angle,
    Duration,
    FixtureId,
    FrameId,
    Length,
    LocationName,
    ModuleId,
    Repeated,
    Speed,
)
from cell.tasks.model import CompensatedTask, ControlPoint, TaskModel
from cell.tasks.path import BallbarTask, PathTask, RealtimeMode, RealtimeTask
from cell.tasks.plant import SimAction
from cell.tasks.polyline import PolylineTask
from cell.tasks.verify import VerifyTask


class CalibrateTask(TaskModel):
    """Co-optimise T_world_base and T_flange_reflector over generated poses (thesis 6.1.1).

    The robot visits ``poses`` poses of the reflector's mount point: positions
    uniform in a cube of half-width ``spread`` about the centre (world axes),
    orientations within ``tilt`` of the centre's. The result is saved in the
    store as the calibrations ``T_world_base`` and ``T_flange_reflector`` (the
    reflector on ``mount``, recorded in the calibration's detail) with the
    residuals, and the task fails if the RMS residuals exceed the limits.
    """

    ELEMENT = "calibrate"
    SAVES: ClassVar[tuple[str, str]] = ("T_world_base", "T_flange_reflector")
    """The names of the calibrations it saves in the store."""

    around: LocationName | None = Field(None, description="centre of the poses")
    pose: PoseModel | None = Field(None, description="centre of the poses, inline")
    mount: Literal["c1", "c2"] = "c2"
    poses: int = Field(20, ge=3, description="thesis 6.1.1: the more pairs the better")
    spread_m: Length = Field(0.2, gt=0.0)
    tilt_rad: Angle = Field(0.35, gt=0.0, le=0.7, description="the 6DOF reflector works to ±40°")
    seed: int = Field(0, ge=0, description="seed of the pose generator")
    settle_s: Duration = Field(0.5, ge=0.0)
    window_s: Duration = Field(1.0, gt=0.0)
    max_rms_position_m: Length = Field(1e-3, gt=0.0)
    max_rms_rotation_rad: Angle = Field(2e-3, gt=0.0)

    def check(self, state: SequenceState) -> None:
        centre = state.target_pose(self, self.around, self.pose, "around")
        state.require_reflector_on(self, self.mount)
        state.require_robot_free_to_move(self)
        if centre is None:
            return
        for axis in range(3):
            for sign in (-1.0, 1.0):
                step = [0.0, 0.0, 0.0]
                step[axis] = sign * self.spread_m
                corner = Pose.from_translation(step) @ centre
                what = f"the pose at centre {'xyz'[axis]}{'+-'[sign < 0]}{self.spread_m * 1e3:g} mm"
                state.require_reachable(self, what, corner, self.mount)
        state.require_reachable(self, "the centre pose", centre, self.mount)

    def summary(self) -> str:
        return f"{self.poses} poses ±{self.spread_m * 1e3:g} mm, reflector on {self.mount}"


class MessageTask(TaskModel):
    """Show the operator an instruction and wait for an acknowledgement (thesis 8.4).

    ``--yes`` acknowledges automatically. The ``simulate`` actions say what the
    instruction does to the cell, for the simulated cell and for the checks.
    """

    ELEMENT = "message"

    text: str = Field(min_length=1)
    timeout_s: Duration | None = Field(None, gt=0.0, description="None: wait for the operator")
    simulate: Annotated[tuple[SimAction, ...], Repeated("simulate")] = ()

    def check(self, state: SequenceState) -> None:
        for action in self.simulate:
            state.apply(self, action)

    def summary(self) -> str:
        text = " ".join(self.text.split())
        return text if len(text) <= 60 else text[:57] + "..."


class ProbeTask(TaskModel):
    """Measure the capto of a module or the drill frame with the reflector on it (fig. 8.6a).

    The mean pose over the window is saved under ``save_as`` for later tasks and
    later runs (e.g. docking "with a known module position", thesis 8.4).
    """

    ELEMENT = "probe"

    target: FixtureId
    save_as: str = Field(min_length=1)
    settle_s: Duration = Field(1.0, ge=0.0, description="the reflector was placed by hand")
    window_s: Duration = Field(2.0, gt=0.0)

    def check(self, state: SequenceState) -> None:
        state.require_reflector_on(self, self.target)

    def saved_locations(self) -> dict[str, str]:
        return {self.save_as: self.target}

    def summary(self) -> str:
        return f"{self.target} → {self.save_as}"


class MoveTask(CompensatedTask):
    """Move a control point to a location: straight (``compensated=false``) or closed
    through the tracker until within tolerance (thesis 7.3)."""

    ELEMENT = "move"

    to: LocationName | None = None
    pose: PoseModel | None = None
    point: ControlPoint = "flange"
    compensated: bool = False
    speed_mps: Speed = Field(0.1, gt=0.0)

    def check(self, state: SequenceState) -> None:
        target = state.target_pose(self, self.to, self.pose, "to")
        state.require_robot_free_to_move(self, carry_unlocked=True)
        if self.compensated:
            state.require_reflector_on_robot(self)
        else:
            loop = set(CompensatedTask.model_fields) - set(TaskModel.model_fields)
            ignored = sorted(self.model_fields_set & loop)
            if ignored:
                state.warning(
                    self,
                    f"{', '.join(ignored)} apply only to a compensated move; "
                    'add compensated="true" or remove them',
                )
        state.require_point_available(self, self.point)
        if target is not None:
            state.require_reachable(self, "the target", target, self.point)
        carried = state.carried_module() if self.point == "capto" else None
        if carried is not None and state.require_within_travel(self, carried, target, "the target"):
            state.require_joints_while_docked(self, carried, target, self.point)
        if self.compensated:
            state.require_decidable(self, target, self.point, "the target")

    def summary(self) -> str:
        target = self.to or "inline pose"
        how = f"compensated {self.tolerance_summary()}" if self.compensated else "uncompensated"
        return f"{self.point} → {target}, {how}"


class AdjustTask(CompensatedTask):
    """Close the loop S = B·L⁻¹·R until the point is at a reference (thesis 4, 8.2).

    With ``module`` the robot moves that docked, unlocked module, and the point
    is its capto, clamped in the chuck (fig. 8.6d-e).
    """

    ELEMENT = "adjust"

    to: LocationName
    module: ModuleId | None = None
    point: ControlPoint = "capto"
    speed_mps: Speed = Field(0.01, gt=0.0, description="approach to the first steer pose")
    rest_rounds: int = Field(
        0,
        ge=0,
        le=20,
        description="with module: the module is measured at rest under soft servo once the "
        "loop converges, and moved on past B by what the rest missed up to this many times "
        "(`cell.controller.handlers.rest`); 0: the thesis's adjust, the capto in the chuck "
        "only",
    )

    def check(self, state: SequenceState) -> None:
        target = state.target_pose(self, self.to, None, "to")
        state.require_reflector_on_robot(self)
        if self.module is None and self.rest_rounds:
            state.error(
                self,
                "rest-rounds lets a module rest under soft servo; without module= there is "
                "none: remove rest-rounds, or name the docked module",
            )
        if self.module is not None:
            state.require_module_moving(self, self.module)
            state.require_reference_of(self, self.to, self.module)
            if self.point != "capto":
                state.error(
                    self,
                    f"adjusting module {self.module!r} controls its capto in the chuck; "
                    f'point="{self.point}" would control another point: use point="capto"',
                )
        else:
            state.require_robot_free_to_move(self)
            state.require_point_available(self, self.point)
        if target is not None:
            state.require_reachable(self, "the reference", target, self.point)
        planned = target
        if self.module is not None:
            planned = state.planned_capto(self.module, self.to)
            if state.require_within_travel(self, self.module, target, "the reference"):
                state.require_joints_while_docked(self, self.module, target, self.point)
        state.require_decidable(self, planned, self.point, "the reference")

    def summary(self) -> str:
        moving = f"{self.module} " if self.module else ""
        return f"{moving}{self.point} → {self.to}, {self.tolerance_summary()}"


class DockTask(CompensatedTask):
    """Dock the chuck with a module (fig. 8.6b-c): go to a stand-off on the capto axis,
    align there with the loop, approach along the axis and clamp."""

    ELEMENT = "dock"

    module: ModuleId
    at: LocationName = Field(description="the capto's pose, usually saved by a probe")
    standoff_m: Length = Field(0.05, gt=0.0)
    speed_mps: Speed = Field(0.1, gt=0.0, description="to the stand-off")
    approach_speed_mps: Speed = Field(0.01, gt=0.0, description="along the capto axis")

    def check(self, state: SequenceState) -> None:
        capto = state.target_pose(self, self.at, None, "at")
        state.require_reflector_on_robot(self)
        state.require_reference_of(self, self.at, self.module)
        state.dock(self, self.module)
        if capto is not None:
            standoff = capto @ Pose.from_translation([0.0, 0.0, self.standoff_m])
            state.require_reachable(self, "the stand-off", standoff, "capto")
            state.require_reachable(self, "the docked pose", capto, "capto")
        state.require_within_travel(self, self.module, capto, "the docked pose")
        planned = state.planned_capto(self.module, self.at)
        if planned is not None:
            standoff = planned @ Pose.from_translation([0.0, 0.0, self.standoff_m])
            state.require_decidable(self, standoff, "capto", "the stand-off")

    def summary(self) -> str:
        return f"{self.module} at {self.at}, stand-off {self.standoff_m * 1e3:g} mm"


class UnlockTask(TaskModel):
    """Unlock a docked module through the PLC, so that the robot can move it (fig. 8.6c)."""

    ELEMENT = "unlock"

    module: ModuleId

    def check(self, state: SequenceState) -> None:
        state.unlock(self, self.module)

    def summary(self) -> str:
        return self.module


class LockTask(TaskModel):
    """Lock a docked, unlocked module where it stands, through the PLC (fig. 8.6f)."""

    ELEMENT = "lock"

    module: ModuleId
    settle_s: Duration = Field(0.5, ge=0.0, description="wait for the clamps")

    def check(self, state: SequenceState) -> None:
        state.lock(self, self.module)

    def summary(self) -> str:
        return self.module


class UndockTask(TaskModel):
    """Release the chuck from a locked module and retreat along its capto axis (fig. 8.6f)."""

    ELEMENT = "undock"

    module: ModuleId
    retreat_m: Length = Field(0.05, gt=0.0)
    speed_mps: Speed = Field(0.01, gt=0.0)

    def check(self, state: SequenceState) -> None:
        state.undock(self, self.module)

    def summary(self) -> str:
        return f"{self.module}, retreat {self.retreat_m * 1e3:g} mm"


class DrillTask(CompensatedTask, RealtimeTask):
    """Drill one hole (thesis 6.2, 8.3): bushing to the hole with the loop, pre-pressure,
    spindle and feed through the PLC with the tracker watching the feed, retract.
    ``realtime`` (off by default) keeps the real-time loop correcting the robot every 4 ms
    from the stand-off through the feed (Bath sec. 7: continuous compensation).

    The hole is in the ``<drill-frame>`` of the references; ``located_by`` names
    a probe of the frame's capto that relocates the frame (thesis eq. 6.14).
    Pre-pressure presses the bushing ``press`` beyond the surface, which the
    thesis found gives the cleaner hole (8.3, figs. 8.2-8.5).
    """

    ELEMENT = "drill"

    frame: FrameId
    hole: str = Field(min_length=1)
    located_by: LocationName | None = None
    standoff_m: Length = Field(0.01, gt=0.0)
    prepressure: bool = True
    press_m: Length = Field(5e-4, gt=0.0)
    feed_timeout_s: Duration = Field(30.0, gt=0.0)
    max_deviation_m: Length = Field(
        3e-4, gt=0.0, description="stop the feed if the bushing moves more (thesis fig. 8.4)"
    )
    retract_m: Length = Field(0.02, gt=0.0)
    speed_mps: Speed = Field(0.05, gt=0.0)
    realtime: RealtimeMode = Field("off", description="continuous compensation of the feed")

    def check(self, state: SequenceState) -> None:
        state.require_reflector_on_robot(self)
        state.require_robot_free_to_move(self)
        state.require_point_available(self, "bushing")
        target = state.hole_pose(self, self.frame, self.hole, self.located_by)
        if target is not None:
            standoff = target @ Pose.from_translation([0.0, 0.0, -self.standoff_m])
            state.require_reachable(self, "the stand-off", standoff, "bushing")
            state.require_reachable(self, "the hole", target, "bushing")
        planned = target
        if planned is None and self.located_by is not None:  # relocated by a probe: use CAD
            frame = state.sequence.references.drill_frame(self.frame)
            hole = frame.hole(self.hole) if frame is not None else None
            planned = frame.T_world_hole(hole) if frame is not None and hole is not None else None
        if planned is not None:
            standoff = planned @ Pose.from_translation([0.0, 0.0, -self.standoff_m])
            state.require_decidable(self, standoff, "bushing", "the stand-off")

    def summary(self) -> str:
        press = f"pre-pressure {self.press_m * 1e3:g} mm" if self.prepressure else "no pre-pressure"
        return f"{self.frame} hole {self.hole}, {press}"


CORE_TASKS: tuple[type[TaskModel], ...] = (
    CalibrateTask,
    MessageTask,
    ProbeTask,
    MoveTask,
    AdjustTask,
    DockTask,
    UnlockTask,
    LockTask,
    UndockTask,
    DrillTask,
    PolylineTask,
    *CALIBRATION_TASKS,
    VerifyTask,
    PathTask,
    BallbarTask,
)
"""Every task type of the core namespace: thesis 8.4's, the calibrations of ch. 6, verify,
the Bath seed's path and ballbar."""
