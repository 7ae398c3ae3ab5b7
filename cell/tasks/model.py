"""The task model: one step of a sequence, as data in SI units, that knows its preconditions."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from cell.compensation import (
    DecisionRule,
    LoopConfig,
)
from cell.tasks.fields import Angle, Duration, Length

if TYPE_CHECKING:
    from cell.tasks.checks import SequenceState

CORE_NAMESPACE = "urn:cell:tasks:1"
"""The XML namespace of the core task types; the version is its last field."""

ControlPoint = Literal["flange", "c1", "c2", "capto", "bushing", "tcp"]
"""The point P whose pose a motion controls (docs/conventions.md frames).

``c1``/``c2`` are the male captos beside the chuck that carry the reflector
(thesis 2.2, table 6.1); ``capto`` is the male capto clamped in the chuck, a
docked module's or a tool's (the thesis's "ext", 6.4), at T_flange_chuck ·
T_chuck_capto; ``bushing`` is the drill's tip when the drill is in the chuck,
at T_flange_capto · T_capto_bushing; ``tcp`` is the milling spindle's cutter tip when the
spindle is in the chuck, at T_flange_capto · T_capto_tcp.
"""


class TaskModel(BaseModel):
    """Base of every task type, core or plug-in.

    A subclass names its XML element with ``ELEMENT`` (and ``NAMESPACE`` for a
    plug-in), declares its parameters as fields in SI units (`cell.tasks.fields`
    says how they read from XML), and may override `check` to state what must
    hold before it can run. Instances are immutable and carry the line of the
    element they came from, so that every later error can point at the file.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    NAMESPACE: ClassVar[str] = CORE_NAMESPACE
    ELEMENT: ClassVar[str] = ""

    id: str | None = Field(None, description="unique name of the task within its file")
    sourceline: int = Field(0, ge=0, description="line of the element (0: not from a file)")

    @classmethod
    def qname(cls) -> str:
        """The element name in Clark notation, ``{namespace}local``."""
        return f"{{{cls.NAMESPACE}}}{cls.ELEMENT}"

    @classmethod
    def type_name(cls) -> str:
        """The name reports and the journal use: the local name for core tasks."""
        return cls.ELEMENT if cls.NAMESPACE == CORE_NAMESPACE else cls.qname()

    @property
    def label(self) -> str:
        """How messages name this task: ``adjust 'adj-hexapod'`` or ``adjust``."""
        return f"{self.type_name()} {self.id!r}" if self.id else self.type_name()

    def check(self, state: SequenceState) -> None:
        """Record in ``state`` what is wrong with running this task at this point.

        Called once per task, in sequence order, after every named module, frame
        and location has been confirmed to exist. Overrides update the plant
        state the task leaves behind (e.g. a docked module).
        """

    def saved_locations(self) -> dict[str, str]:
        """Locations this task saves for later tasks: name → what it measured."""
        return {}

    def summary(self) -> str:
        """One line for people, e.g. in ``cell validate``."""
        return ""


_LOOP = LoopConfig.model_fields
"""The loop's defaults have one source, `cell.compensation.LoopConfig`."""


class CompensatedTask(TaskModel):
    """A task that closes a motion through the tracker with S = B·L⁻¹·R (thesis ch. 4).

    The defaults are the thesis's: a_p = 0.05 mm and a_r = 0.0005 rad (4.6),
    K = 1 (4.5.1), and the module positioning result of 8.2, ±50 µm and
    ±0.0005 rad within 10 s.
    """

    position_tolerance_m: Length = Field(
        _LOOP["position_tolerance_m"].default, gt=0.0, description="a_p, thesis 4.6"
    )
    rotation_tolerance_rad: Angle = Field(
        _LOOP["rotation_tolerance_rad"].default, gt=0.0, description="a_r, thesis 4.6"
    )
    gain: float = Field(
        _LOOP["gain"].default, gt=0.0, lt=2.0, description="K, stable for 0 < K < 2 (eq. 4.14)"
    )
    max_iterations: int = Field(
        _LOOP["max_iterations"].default, ge=1, description="steer commands before giving up"
    )
    timeout_s: Duration = Field(
        _LOOP["timeout_s"].default, gt=0.0, description="thesis 8.2: within 10 s"
    )
    settle_s: Duration = Field(0.3, ge=0.0, description="wait after a motion before measuring")
    window_s: Duration | None = Field(
        None,
        gt=0.0,
        description="measurements averaged per step; None: chosen from the tracker's "
        "vibration spectrum (`cell.uncertainty.choose_window`)",
    )
    max_step_position_m: Length = Field(
        _LOOP["max_step_position_m"].default, gt=0.0, description="saturation of one correction"
    )
    max_step_rotation_rad: Angle = Field(
        _LOOP["max_step_rotation_rad"].default, gt=0.0, description="saturation of one correction"
    )
    decision_rule: DecisionRule = Field(
        _LOOP["decision_rule"].default, description=_LOOP["decision_rule"].description
    )

    def loop_config(self) -> LoopConfig:
        """The compensation loop's settings for this task (`cell.compensation`)."""
        return LoopConfig(
            gain=self.gain,
            position_tolerance_m=self.position_tolerance_m,
            rotation_tolerance_rad=self.rotation_tolerance_rad,
            max_step_position_m=self.max_step_position_m,
            max_step_rotation_rad=self.max_step_rotation_rad,
            max_iterations=self.max_iterations,
            timeout_s=self.timeout_s,
            decision_rule=self.decision_rule,
        )

    def tolerance_summary(self) -> str:
        guarded = ", guarded" if self.decision_rule == "guarded" else ""
        return (
            f"±{self.position_tolerance_m * 1e6:.0f} µm / ±{self.rotation_tolerance_rad:.4g} rad"
            f"{guarded}, K={self.gain:g}, ≤{self.max_iterations} steps in {self.timeout_s:g} s"
        )
