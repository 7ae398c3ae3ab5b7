"""cell.report: the run report model, its JSON Schema, and atomic writing."""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from cell.pose_model import PoseModel
from cell.report import (
    CalibrationUsed,
    ReportError,
    Residual,
    RunReport,
    TaskReport,
    read_report,
    report_json_schema,
    report_path,
    write_report,
)

T0 = datetime(2026, 12, 14, 15, 30, tzinfo=UTC)


def report(status: str = "completed", run_id: str = "20261214-153000-hexapod-0a1b") -> RunReport:
    return RunReport(
        run_id=run_id,
        status=status,  # type: ignore[arg-type]
        task_file="tasks/hexapod.xml",
        task_sha256="ab" * 32,
        cell_id="lab",
        simulation=True,
        started_at=T0,
        finished_at=T0 + timedelta(seconds=42),
        duration_s=42.0,
        tasks=[
            TaskReport(
                index=0,
                type="probe",
                status="completed",
                duration_s=3.0,
                saved=["hexapod-1.as-found"],
            ),
            TaskReport(
                index=1,
                id="adjust-hexapod",
                type="adjust",
                sourceline=30,
                status="completed",
                duration_s=7.5,
                iterations=4,
                residual=Residual(position_m=3.1e-5, rotation_rad=2.2e-4),
                truth_residual=Residual(position_m=3.9e-5, rotation_rad=2.9e-4),
            ),
            TaskReport(
                index=2,
                type="drill",
                status="failed",
                duration_s=1.0,
                truth_hole_position_error_m=1.2e-4,
                error="feed timed out after 30 s",
            ),
        ],
        calibrations=[
            CalibrationUsed(
                name="T_world_base",
                calibration_id=3,
                created_at=T0,
                pose=PoseModel(position_m=(5.3, 0.0, 0.0)),
            )
        ],
    )


def test_report_round_trips_through_json(tmp_path: Path) -> None:
    written = write_report(report(), tmp_path)
    assert written == report_path(tmp_path, "20261214-153000-hexapod-0a1b")
    data = json.loads(written.read_text())
    assert data["schema"] == "cell-run-report/1"
    assert data["status"] == "completed"
    assert data["tasks"][1]["residual"] == {"position_m": 3.1e-5, "rotation_rad": 2.2e-4}
    assert data["tasks"][1]["truth_residual"]["position_m"] == 3.9e-5
    assert data["tasks"][2]["truth_hole_position_error_m"] == 1.2e-4
    assert read_report(written) == report()
    assert written.stat().st_mode & 0o777 == 0o640  # the operators (owner and group) only


def test_a_crash_while_writing_leaves_the_previous_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_report(report(status="failed"), tmp_path)
    before = path.read_bytes()

    def crash(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        write_report(report(status="completed"), tmp_path)
    assert path.read_bytes() == before
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind


def test_invalid_reports_are_refused_with_the_file_named(tmp_path: Path) -> None:
    bad = tmp_path / "report.json"
    bad.write_text(json.dumps({"schema": "cell-run-report/1", "status": "done"}))
    with pytest.raises(ReportError, match=r"report.json: not a cell-run-report/1 report: .*status"):
        read_report(bad)
    with pytest.raises(ReportError, match="no such report"):
        read_report(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="greater than or equal to 0"):
        Residual(position_m=-1.0, rotation_rad=0.0)


def test_json_schema_describes_the_report() -> None:
    schema = json.loads(report_json_schema())
    assert schema["$id"] == "urn:cell:cell-run-report/1"
    assert set(schema["required"]) >= {
        "run_id",
        "status",
        "task_file",
        "started_at",
        "finished_at",
        "tasks",
    }
    assert schema["properties"]["status"]["enum"] == ["completed", "failed", "aborted"]
    task = schema["$defs"]["TaskReport"]["properties"]
    assert {
        "type",
        "status",
        "duration_s",
        "iterations",
        "residual",
        "truth_residual",
        "truth_hole_position_error_m",
        "error",
    } <= set(task)
    assert "position_m" in schema["$defs"]["Residual"]["properties"]


def test_calibration_used_comes_from_the_store(tmp_path: Path) -> None:
    from cell.geometry import Pose
    from cell.store import Store

    with Store.open(tmp_path) as store:
        saved = store.save_calibration(
            "T_world_base",
            Pose.from_translation([5.3, 0.0, 0.0]),
            residual_position_m=4e-5,
            residual_rotation_rad=1e-5,
        )
    used = CalibrationUsed.from_saved(saved)
    assert (used.name, used.calibration_id, used.run_id) == ("T_world_base", saved.id, None)
    assert used.pose.position_m == (5.3, 0.0, 0.0)
    assert used.residual_rms == Residual(position_m=4e-5, rotation_rad=1e-5)
