"""The run report: what a run did and how well, as ``runs/<run-id>/report.json``.

Values are SI and say so in their names (docs/conventions.md). Figures labelled
``truth_`` exist only in simulation: they compare with the simulated world's
ground truth, which the controller never sees while it runs.
"""

from __future__ import annotations

import json
import os
import tempfile
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from cell.pose_model import PoseModel
from cell.uncertainty import PointUncertainty

if TYPE_CHECKING:
    from cell.store import SavedPose

REPORT_SCHEMA: Final = "cell-run-report/1"
REPORT_NAME = "report.json"

RunStatus = Literal["completed", "failed", "aborted"]
TaskReportStatus = Literal["completed", "failed", "aborted", "not_run"]


class _Report(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)


class Residual(_Report):
    """Errors about the controlled point: ε_p and ε_r (thesis eqs. 4.15-4.16)."""

    position_m: float = Field(ge=0.0)
    rotation_rad: float = Field(ge=0.0)


class VerifiedItem(_Report):
    """One verified item of a final state: a hole, or a released module's capto."""

    name: str
    measured: Residual
    truth: Residual | None = Field(None, description="simulation truth, never measured")
    within_tolerance: bool


class RealtimeReport(_Report):
    """What the real-time loop did during a path task (the robot agent's figures)."""

    cycles: int = Field(ge=0)
    late_cycles: int = Field(ge=0, description="corrections that missed the cycle's deadline")
    stale_cycles: int = Field(ge=0, description="cycles held on a stale measurement")
    error_rms_m: float = Field(ge=0.0, description="the loop's own error (tracker against plan)")
    error_p95_m: float = Field(ge=0.0)
    error_max_m: float = Field(ge=0.0)
    latency_p50_s: float | None = Field(None, description="tracker sample to correction")
    stopped: str | None = Field(None, description="why the loop stopped the path, if it did")


class BallbarReport(_Report):
    """Simulation: what the ballbar read (from truth), as Renishaw's analysis gives it."""

    rms_m: float = Field(ge=0.0)
    p95_m: float = Field(ge=0.0)
    radius_error_m: float
    max_m: float = Field(ge=0.0)
    samples: int = Field(ge=0)


class RestReport(_Report):
    """A module adjust's rests: the module measured with the robot compliant (where it stays
    once released), and how far the capto was moved on past the loop's end for them
    (`cell.controller.handlers.rest`)."""

    rounds: int = Field(ge=1, description="rests measured")
    residual: Residual = Field(description="the last rest, measured against B")
    moved_on: Residual = Field(description="the steps' sum, from where the loop ended")
    truth_residual: Residual | None = Field(None, description="simulation: the true errors then")


class TaskReport(_Report):
    index: int = Field(ge=0, description="position in the sequence, from 0")
    id: str | None = None
    type: str = Field(description="element name; {namespace}name for plug-in tasks")
    sourceline: int = Field(0, ge=0)
    status: TaskReportStatus
    started_at: datetime | None = None
    finished_at: datetime | None = None
    duration_s: float | None = Field(None, ge=0.0)
    iterations: int | None = Field(None, ge=0, description="compensation steps taken")
    residual: Residual | None = Field(None, description="the last measured errors")
    uncertainty: PointUncertainty | None = Field(
        None, description="U(P) of the last measurement at the controlled point (k = 2)"
    )
    decision_rule: Literal["simple", "guarded"] | None = Field(
        None, description="how the residual was accepted: simple ε ≤ a, guarded ε + U ≤ a"
    )
    truth_residual: Residual | None = Field(None, description="simulation: the true errors")
    truth_loop_residual: Residual | None = Field(
        None,
        description="simulation: the true errors of the point the loop steered, through the "
        "controller's own T_reflector_P (the tracker and the loop, without the errors of the "
        "relations the chain assumes)",
    )
    truth_hole_position_error_m: float | None = Field(
        None, ge=0.0, description="simulation: drilled hole against the planned one"
    )
    tolerance: Residual | None = Field(
        None, description="a verification's tolerance: a_p and a_r of the final state"
    )
    truth_verified: Residual | None = Field(
        None,
        description="simulation: the true errors of the verified final state (a released "
        "module's capto, the worst hole), against the same reference",
    )
    verified: list[VerifiedItem] = Field(
        default_factory=list, description="a verification's items: each hole, or the module"
    )
    uncertainty_k2: Residual | None = Field(
        None, description="a calibration's expanded uncertainty (k = 2) of what it saved"
    )
    realtime: RealtimeReport | None = Field(None, description="the real-time loop's figures")
    rest: RestReport | None = Field(None, description="a module adjust's rest under soft servo")
    truth_ballbar: BallbarReport | None = Field(
        None, description="simulation: the ballbar's reading of a ballbar task"
    )
    saved: list[str] = Field(default_factory=list, description="calibrations/locations saved")
    error: str | None = Field(None, description="why the task failed or was aborted")
    declared_payload_kg: float | None = Field(
        None, ge=0.0, description="the tool load declared to the robot during the task"
    )
    feedforward_m: float | None = Field(
        None, ge=0.0, description="the learnt model's correction added to the approach"
    )


class CalibrationUsed(_Report):
    """A calibration the run relied on, as the store held it."""

    name: str
    calibration_id: int
    created_at: datetime
    run_id: str | None = Field(None, description="the run that measured it")
    method: str | None = None
    pose: PoseModel
    residual_rms: Residual | None = None
    uncertainty_k2: Residual | None = Field(
        None, description="expanded uncertainty (k = 2) of the relation, as its task stated it"
    )
    valid_for: dict[str, str | float] = Field(
        default_factory=dict, description="what it holds for: the reflector's mount, a depth"
    )

    @classmethod
    def from_saved(cls, saved: SavedPose) -> CalibrationUsed:
        residual = None
        if saved.residual_position_m is not None and saved.residual_rotation_rad is not None:
            residual = Residual(
                position_m=saved.residual_position_m, rotation_rad=saved.residual_rotation_rad
            )
        detail = saved.detail
        uncertainty = detail.get("uncertainty_k2")
        return cls(
            name=saved.name,
            calibration_id=saved.id,
            created_at=saved.created_at,
            run_id=saved.run_id,
            method=detail.get("method"),
            pose=PoseModel.from_pose(saved.pose),
            residual_rms=residual,
            uncertainty_k2=Residual.model_validate(uncertainty) if uncertainty else None,
            valid_for={k: detail[k] for k in ("mount", "depth_m", "frame") if k in detail},
        )


class NominalRelation(_Report):
    """A relation the run used without a calibration of it (``--allow-nominal``)."""

    name: str
    source: str = Field(description="where its value came from")
    calibrated_by: str = Field(description="the task type that calibrates it")


class ModuleLeft(_Report):
    """A module the run left in the chuck: its brake, and what the operator must do."""

    module: str
    docked: bool
    locked: bool | None = Field(description="its locked sensor at the end; None: unknown")
    locked_by_controller: bool = Field(
        False, description="the run stopped while it was unlocked and the controller locked it"
    )
    action: str = Field(description="what the operator must do before the next run")


class RunReport(_Report):
    schema_: Literal["cell-run-report/1"] = Field(REPORT_SCHEMA, alias="schema")
    run_id: str
    status: RunStatus
    task_file: str
    task_sha256: str
    cell_id: str
    simulation: bool
    started_at: datetime
    finished_at: datetime
    duration_s: float = Field(ge=0.0)
    tasks: list[TaskReport]
    calibrations: list[CalibrationUsed] = Field(
        default_factory=list, description="every calibrated relation the run used"
    )
    nominal_relations: list[NominalRelation] = Field(
        default_factory=list,
        description="every relation a calibration measures that the run used nominal",
    )
    allow_nominal: bool = Field(False, description="run with --allow-nominal")
    modules_left: list[ModuleLeft] = Field(
        default_factory=list, description="modules the run left docked, and what to do"
    )
    error: str | None = Field(None, description="why the run failed or was aborted")


class ReportError(ValueError):
    """A report file that cannot be read; the message names the file."""


def report_path(runs_dir: str | Path, run_id: str) -> Path:
    return Path(runs_dir) / run_id / REPORT_NAME


def write_report(report: RunReport, runs_dir: str | Path) -> Path:
    """Write ``<runs_dir>/<run_id>/report.json`` atomically: a crash leaves the old or the new.

    The JSON goes to a temporary file in the same folder, is flushed to disk,
    and replaces the report by rename, which POSIX makes atomic.
    """
    path = report_path(runs_dir, report.run_id)
    if not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        os.chmod(path.parent, 0o750)  # a run's folder is for the cell's operators only
    text = report.model_dump_json(by_alias=True, indent=2)
    fd, tmp = tempfile.mkstemp(prefix=".report-", suffix=".json.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text + "\n")
            out.flush()
            os.fsync(out.fileno())
        os.chmod(tmp, 0o640)  # mkstemp makes it 0600; a report is for the operators' group
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
    return path


def read_report(path: str | Path) -> RunReport:
    file = Path(path)
    try:
        return RunReport.model_validate_json(file.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ReportError(f"{file}: no such report") from exc
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()
        )
        raise ReportError(f"{file}: not a {REPORT_SCHEMA} report: {problems}") from exc


def report_json_schema() -> str:
    """The JSON Schema of `RunReport`, as ``cell schema report`` prints it."""
    schema = RunReport.model_json_schema(by_alias=True)
    schema["$id"] = f"urn:cell:{REPORT_SCHEMA}"
    return json.dumps(schema, indent=2, ensure_ascii=False)
