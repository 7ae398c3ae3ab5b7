"""``verify``: the final state measured after the process step, against its reference.

A green report must mean that the part is where it belongs, not only that the last reading
at the reflector was within tolerance (the released module springs back, a hole is drilled
where the feed left the bushing). So a run ends by measuring what it made, as a real cell
would:

- a released module (``module`` and ``against``): after lock and undock, with the reflector
  on the module's Capto, T_world_capto = T_world_reflector · T_capto_reflector⁻¹ against the
  reference location;
- drilled holes (``frame`` and ``holes``): the ball prism on the plate's datum faces fixes
  the plate's frame (thesis 6.3), then on each hole's edge, where it sits on the hole's axis
  √(r² − ρ²) above the plate: each hole's position in the plate against its plan.

Out of ``position-tolerance`` or ``rotation-tolerance`` (measured) the task fails with the
figure and the tolerance, by the task's ``decision-rule``: ``simple`` ε ≤ a (the thesis's
acceptance) or ``guarded`` ε + U(P) ≤ a (ISO 14253-1), U(P) the expanded uncertainty (k = 2)
of the measurement (`cell.uncertainty`). In simulation the report adds the truth of the same
final state.
"""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from cell.compensation import DecisionRule
from cell.tasks.calibrations import _Probing
from cell.tasks.checks import ModuleCondition, SequenceState
from cell.tasks.fields import Angle, FrameId, Length, LocationName, ModuleId
from cell.tasks.plant import ROBOT_MOUNTS

__all__ = ["VerifyTask"]


class VerifyTask(_Probing):
    """Measure a released module (``module``, ``against``) or drilled holes (``frame``,
    ``holes``, whitespace-separated ids) after the process step."""

    ELEMENT = "verify"

    module: ModuleId | None = None
    against: LocationName | None = Field(None, description="the module's reference")
    frame: FrameId | None = None
    holes: tuple[str, ...] = Field((), description="hole ids of the frame, e.g. 'h1 h2'")
    position_tolerance_m: Length = Field(5e-5, gt=0.0, description="a_p of the final state")
    rotation_tolerance_rad: Angle = Field(5e-4, gt=0.0, description="a_r (a module only)")
    top_points: int = Field(8, ge=3, description="holes: the plate's datum faces")
    front_points: int = Field(4, ge=2)
    upper_points: int = Field(3, ge=1)
    decision_rule: DecisionRule = Field(
        "simple", description="simple: ε ≤ a (thesis 4.6); guarded: ε + U(P) ≤ a (ISO 14253-1)"
    )

    @field_validator("holes", mode="before")
    @classmethod
    def _split(cls, value: object) -> object:
        return tuple(value.split()) if isinstance(value, str) else value

    @model_validator(mode="after")
    def _one_kind(self) -> VerifyTask:
        module = self.module is not None or self.against is not None
        holes = self.frame is not None or bool(self.holes)
        if module == holes:
            raise ValueError(
                'give either module="..." with against="..." (a released module) or '
                'frame="..." with holes="..." (drilled holes)'
            )
        if module and (self.module is None or self.against is None):
            raise ValueError('a module\'s verification needs both module="..." and against="..."')
        if holes and (self.frame is None or not self.holes):
            raise ValueError('a verification of holes needs both frame="..." and holes="..."')
        return self

    def check(self, state: SequenceState) -> None:
        if self.module is not None:
            assert self.against is not None
            state.target_pose(self, self.against, None, "against")
            state.require_reference_of(self, self.against, self.module)
            state.require_reflector_on(self, self.module)
            condition = state.modules.get(self.module)
            if condition is not None and condition is not ModuleCondition.FREE:
                state.error(
                    self,
                    f"{self.label} measures {self.module} released, but it is "
                    f"{condition.value}: lock and undock it first",
                )
            return
        assert self.frame is not None
        frame = state.sequence.references.drill_frame(self.frame)
        if frame is None:
            state.error(self, f'{self.label}: no <drill-frame id="{self.frame}"> in <references>')
            return
        unknown = [h for h in self.holes if frame.hole(h) is None]
        if unknown:
            state.error(
                self,
                f"{self.label}: hole(s) {', '.join(unknown)} are not in <drill-frame "
                f'id="{self.frame}"> (line {frame.sourceline})',
            )
        if state.reflector in ROBOT_MOUNTS and state.tool == "drill":
            state.warning(self, f"{self.label}: the drill is still in the chuck over the plate")

    def summary(self) -> str:
        guarded = ", guarded" if self.decision_rule == "guarded" else ""
        if self.module is not None:
            tolerance = (
                f"±{self.position_tolerance_m * 1e6:.0f} µm / "
                f"±{self.rotation_tolerance_rad:.4g} rad"
            )
            return f"{self.module} released against {self.against}, {tolerance}{guarded}"
        holes = " ".join(self.holes)
        return f"{self.frame} holes {holes}, ±{self.position_tolerance_m * 1e3:g} mm{guarded}"
