"""The calibration task types of thesis ch. 6 beyond the co-optimisation (6.1.1, ``calibrate``).

Each measures one relation that no tracker reading of the reflector can see, saves it in the
store with its fit's residual and expanded uncertainty, and later runs use it (a run that
would use such a relation nominal is refused unless ``--allow-nominal``):

- ``calibrate-adapter``: the reflector's Capto adapter, T_capto_reflector;
- ``calibrate-frame``: the drill plate in its frame's Capto, T_capto_frame (6.3);
- ``calibrate-bushing``: the drill's bushing tip, T_reflector_bushing, for one hole depth (6.2);
- ``calibrate-chuck``: a male Capto clamped in the chuck, T_c2_capto (6.4, eq. 6.19).

The ball prism (SMR) probes surfaces while the 6DOF reflector stays where it is; the points
are given here as counts and the controller spreads them over the nominal surfaces.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field, model_validator

from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.tasks.checks import SequenceState
from cell.tasks.fields import (
    Duration,
    FixtureId,
    FrameId,
    Length,
    LocationName,
    ModuleId,
    Speed,
)
from cell.tasks.model import CompensatedTask, TaskModel

__all__ = [
    "CALIBRATION_TASKS",
    "CalibrateAdapterTask",
    "CalibrateBushingTask",
    "CalibrateChuckTask",
    "CalibrateFrameTask",
]


class _Probing(TaskModel):
    """The timing of each ball point: the operator holds the ball still for a window."""

    point_settle_s: Duration = Field(0.2, ge=0.0, description="after the ball is placed")
    point_window_s: Duration = Field(1.0, gt=0.0, description="averaged per ball point")
    settle_s: Duration = Field(1.0, ge=0.0, description="before the reflector's window")
    window_s: Duration = Field(2.0, gt=0.0, description="the reflector's 6DOF window")


class CalibrateAdapterTask(_Probing):
    """T_capto_reflector, the reflector's Capto adapter, on one fixed Capto (a module's or
    the drill frame's): ball points on its face and on its polygon's three flats with the
    adapter off, then the reflector on it at index 0 (`cell.calibration.adapter`).

    The adapter must not be on ``target`` when the task starts; it is on it at the end.
    """

    ELEMENT = "calibrate-adapter"
    SAVES: ClassVar[tuple[str, ...]] = ("T_capto_reflector",)

    target: FixtureId
    face_points: int = Field(12, ge=3, description="on a ring about the capto's axis")
    face_radius_m: Length = Field(0.025, gt=0.0, le=0.0315, description="of that ring")
    flat_points: int = Field(4, ge=1, description="along each of the three flats")
    max_rms_m: Length = Field(5e-5, gt=0.0, description="the fit's RMS residual, at most")

    def check(self, state: SequenceState) -> None:
        if state.reflector == self.target:
            state.error(
                self,
                f"{self.label} probes the face of {self.target}'s Capto, where line "
                f"{state.reflector_line} put the reflector: move the reflector elsewhere first",
            )
        state.reflector, state.reflector_line = self.target, self.sourceline

    def summary(self) -> str:
        return f"on {self.target}: {self.face_points} face + 3×{self.flat_points} flat points"


class CalibrateFrameTask(_Probing):
    """T_capto_frame of the drill frame (thesis 6.3, eqs. 6.14-6.18): ball points on the
    plate's top, front and upper faces fix the plate's frame, the reflector on the frame's
    Capto fixes the Capto; T_capto_frame = T_world_capto⁻¹ · T_world_frame."""

    ELEMENT = "calibrate-frame"
    SAVES: ClassVar[tuple[str, ...]] = ("T_capto_frame",)

    frame: FrameId
    top_points: int = Field(8, ge=3)
    front_points: int = Field(4, ge=2)
    upper_points: int = Field(3, ge=1)
    max_rms_m: Length = Field(5e-5, gt=0.0, description="the fit's RMS residual, at most")

    def check(self, state: SequenceState) -> None:
        state.require_reflector_on(self, self.frame)

    def summary(self) -> str:
        points = f"{self.top_points} + {self.front_points} + {self.upper_points}"
        return f"{self.frame}: {points} plate points, reflector on its Capto"


class CalibrateBushingTask(_Probing):
    """T_reflector_bushing (thesis 6.2, eqs. 6.9-6.13) with the drill in the chuck and the
    reflector on ``mount``: ball points in the bushing's tip hole, on its face and on its
    sleeve (`cell.calibration.bushing`), then the reflector; valid for holes of ``depth``
    (the sleeve is screwed in or out for another depth, and must then be measured again).

    The robot first presents the bushing at ``pose`` or ``at`` (world, uncompensated), or
    stays where it is.
    """

    ELEMENT = "calibrate-bushing"
    SAVES: ClassVar[tuple[str, ...]] = ("T_reflector_bushing",)

    depth_m: Length = Field(gt=0.0, description="the hole depth the sleeve is set for")
    mount: Literal["c1", "c2"] = "c2"
    at: LocationName | None = Field(None, description="where to present the bushing")
    pose: PoseModel | None = Field(None, description="or inline")
    tip_points: int = Field(3, ge=1, description="the ball re-seated in the tip hole")
    front_points: int = Field(6, ge=3)
    sleeve_points: int = Field(8, ge=4)
    speed_mps: Speed = Field(0.1, gt=0.0)
    max_rms_m: Length = Field(5e-5, gt=0.0, description="the fit's RMS residual, at most")

    def check(self, state: SequenceState) -> None:
        state.require_reflector_on(self, self.mount)
        state.require_robot_free_to_move(self)
        state.require_point_available(self, "bushing")
        if state.tool == "unknown":
            state.warning(self, f"{self.label} needs the drill in the chuck; no message put it")
        if self.at is not None and self.pose is not None:
            state.error(self, f'{self.label} has both at="..." and an inline pose: give one')
        target = None
        if self.at is not None or self.pose is not None:
            target = state.target_pose(self, self.at, self.pose, "at")
        if target is not None:
            state.require_reachable(self, "the presentation pose", target, "bushing")

    def summary(self) -> str:
        return f"for {self.depth_m * 1e3:g} mm holes, reflector on {self.mount}"


class CalibrateChuckTask(CompensatedTask):
    """T_c2_capto, a male Capto clamped in the chuck seen from the reflector on c2 (thesis
    6.4, eq. 6.19: T^C2_ext = (T_Tr_C2)⁻¹ · T_Tr_ext), before any docking guided by it.

    ``method="dock"``, the thesis's: the chuck docks with the locked module probed at
    ``at``, the reflector on c2 is measured while docked, the chuck releases and backs off,
    the operator moves the reflector to the module's Capto, which is measured there:
    T_c2_capto = T_world_c2⁻¹ · T_world_reflector · T_capto_reflector⁻¹. The module must not
    move: it stays locked, the docking may clamp under soft servo (``soft-servo``; default
    the controller's ``soft_servo_docking``) so that the robot rather than the module takes
    up what misalignment is left, and the module's Capto is measured again after the
    release (the task fails if it moved more than ``max-module-shift``). The reflector is
    on the module at the end.

    ``method="chuck"``: the robot stands still, the reflector is measured on c2, then with
    its adapter's Capto clamped in the chuck (the "ext" of eq. 6.19 is then the adapter's
    own Capto, in the same seat a module's takes), and goes back to c2. Nothing is pushed:
    the error of a stiff robot clamping a locked module is not in it.
    """

    ELEMENT = "calibrate-chuck"
    SAVES: ClassVar[tuple[str, ...]] = ("T_c2_capto",)

    method: Literal["dock", "chuck"] = "dock"
    module: ModuleId | None = None
    at: LocationName | None = Field(None, description="the module's capto, probed before")
    standoff_m: Length = Field(0.05, gt=0.0)
    retreat_m: Length = Field(0.05, gt=0.0)
    speed_mps: Speed = Field(0.1, gt=0.0, description="to the stand-off")
    approach_speed_mps: Speed = Field(0.01, gt=0.0, description="along the capto axis")
    soft_servo: bool | None = None
    max_module_shift_m: Length = Field(
        1e-4,
        gt=0.0,
        description="the re-probe against the probe: two acquisitions of the tracker differ "
        "by its distance meter's offset, ±25 µm 2σ each (table 5.5)",
    )
    probe_settle_s: Duration = Field(1.0, ge=0.0)
    probe_window_s: Duration = Field(2.0, gt=0.0)

    @model_validator(mode="after")
    def _method_needs(self) -> CalibrateChuckTask:
        if self.method == "dock" and (self.module is None or self.at is None):
            raise ValueError('method="dock" needs module="..." and at="..." (its probe)')
        if self.method == "chuck" and (self.module is not None or self.at is not None):
            raise ValueError('method="chuck" docks nothing: leave out module= and at=')
        return self

    def check(self, state: SequenceState) -> None:
        state.require_reflector_on_robot(self)
        if self.method == "chuck":
            state.require_robot_free_to_move(self)
            if state.tool in ("drill", "spindle"):
                state.error(
                    self,
                    f"{self.label} clamps the reflector in the chuck, but line "
                    f"{state.tool_line} put the {state.tool} there: remove it first",
                )
            return
        assert self.at is not None
        assert self.module is not None
        capto = state.target_pose(self, self.at, None, "at")
        state.require_reference_of(self, self.at, self.module)
        state.dock(self, self.module)
        if capto is not None:
            standoff = capto @ Pose.from_translation([0.0, 0.0, self.standoff_m])
            state.require_reachable(self, "the stand-off", standoff, "capto")
            state.require_reachable(self, "the docked pose", capto, "capto")
        state.undock(self, self.module)
        state.reflector, state.reflector_line = self.module, self.sourceline

    def summary(self) -> str:
        if self.method == "chuck":
            return "the reflector on c2, then clamped in the chuck"
        return f"docked on {self.module} at {self.at}, then the reflector on its Capto"


CALIBRATION_TASKS: tuple[type[TaskModel], ...] = (
    CalibrateAdapterTask,
    CalibrateFrameTask,
    CalibrateBushingTask,
    CalibrateChuckTask,
)
