"""``cell correct``: the off-line mirror correction of a path from its recorded run (seed 002)."""

from __future__ import annotations

import hashlib
import sys
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cell.cli import app
from cell.store import DEFAULT_RUNS_DIR

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from cell.correction.pipeline import Correction
    from cell.correction.record import PathRecord

HELP = (
    "Correct a path off-line from a run that measured it (seed 002, 3.3): synchronise the "
    "measured path with the program on its pause, take the error at every measured point, "
    "smooth it by a linear regression per zone chosen against the sensor's σ, and write the "
    "task file again with the path's points moved against the error (as many points as "
    "before). A run of a corrected file corrects again; with --previous (the run of the "
    "program it was corrected from) the step takes the error's response to the program, "
    "identified from the two runs, into account. Exit 0 when written, 1 when the run cannot "
    "be corrected, 2 when an input is invalid."
)


class Smoothing(StrEnum):
    zones = "zones"
    raw = "raw"


@app.command("correct", help=HELP)
def correct_command(
    run: Annotated[str, typer.Argument(help="run id (or a unique prefix, or latest)")],
    task: Annotated[str, typer.Option("--task", help="the polyline's task id in that run")],
    out: Annotated[Path, typer.Option("--out", help="the corrected task file to write")],
    runs_dir: Annotated[Path, typer.Option(help="runs folder of the store")] = DEFAULT_RUNS_DIR,
    smoothing: Annotated[
        Smoothing,
        typer.Option(help="zones: the seed's regression; raw: the naive mirror, unsmoothed"),
    ] = Smoothing.zones,
    sigma_mm: Annotated[
        float | None,
        typer.Option("--sigma", min=1e-6, help="the sensor's σ, mm (default: seen in the pause)"),
    ] = None,
    previous: Annotated[
        str | None,
        typer.Option(metavar="RUN", help="the run of the program this run's was corrected from"),
    ] = None,
    orientation: Annotated[
        bool, typer.Option(help="correct the orientation too (the seed's six coordinates)")
    ] = False,
    krl: Annotated[Path | None, typer.Option(help="also write the path as KUKA KRL (.src)")] = None,
    rapid: Annotated[
        Path | None, typer.Option(help="also write the path as an ABB RAPID module (.mod)")
    ] = None,
) -> None:
    """``cell correct``: see `HELP` and docs/mirror-correction.md."""
    from cell.correction import CorrectionError
    from cell.correction.pipeline import correct
    from cell.store import Store, StoreError
    from cell.taskxml import TaskFileError

    try:
        with Store.open(runs_dir, create=False) as store:
            record_run = store.find_run(run)
            record = _record(store.run_dir(record_run.run_id), task)
            before = None
            if previous is not None:
                previous_run = store.find_run(previous)
                before = _record(store.run_dir(previous_run.run_id), task)
            sha256 = record_run.task_sha256
    except StoreError as exc:
        _fail(str(exc), 1)
    except _RecordError as exc:
        _fail(str(exc), 2)
    try:
        result = correct(
            record,
            method=smoothing.value,
            sigma_m=None if sigma_mm is None else sigma_mm * 1e-3,
            orientation=orientation,
            previous=before,
        )
    except CorrectionError as exc:
        _fail(f"run {record.run_id}, task {task!r}: {exc}", 1)
    try:
        text = _rewritten(record, result, sha256)
    except (TaskFileError, OSError) as exc:
        _fail(str(exc), 2)
    out.write_bytes(text)
    _print_summary(record, result, out, before)
    _export(record, result, krl, rapid)


class _RecordError(Exception):
    pass


def _fail(message: str, code: int) -> None:
    print(f"cell correct: {message}", file=sys.stderr)
    raise typer.Exit(code)


def _record(run_dir: Path, task: str) -> PathRecord:
    from pydantic import ValidationError

    from cell.correction.record import PathRecord

    files = sorted(run_dir.glob("path-*.json"))
    matching = [f for f in files if f.stem.split("-", 2)[-1] == task]
    if not matching:
        known = ", ".join(f.stem.split("-", 2)[-1] for f in files) or "none"
        raise _RecordError(
            f"{run_dir}: no path record of task {task!r} (paths recorded in this run: {known})"
        )
    try:
        return PathRecord.model_validate_json(matching[-1].read_bytes())
    except ValidationError as exc:
        raise _RecordError(f"{matching[-1]}: not a path record: {exc}") from exc


def _rewritten(record: PathRecord, result: Correction, sha256: str) -> bytes:
    from cell.geometry import Pose
    from cell.taskxml.rewrite import replace_path

    source = Path(record.task_file)
    xml = source.read_bytes()
    if hashlib.sha256(xml).hexdigest() != sha256:
        from cell.tasks.checks import Problem
        from cell.taskxml import TaskFileError

        message = (
            f"changed since run {record.run_id}; correct from the file as it was run "
            "(restore it), or run the changed file first"
        )
        raise TaskFileError([Problem(str(source), 0, message)])
    program = result.program
    rotations = program.rotations
    assert rotations is not None

    def pose(p: NDArray[np.float64], R: NDArray[np.float64]) -> Pose:
        from scipy.spatial.transform import Rotation

        return Pose.from_quat(p, Rotation.from_matrix(R).as_quat(scalar_first=True))

    points = [pose(p, R) for p, R in zip(program.positions_m, rotations, strict=True)]
    targets = [t.to_pose() for t in record.targets]
    return replace_path(
        xml, record.task_id, points, targets, record.correction_pass + 1, str(source)
    )


def _print_summary(
    record: PathRecord, result: Correction, out: Path, previous: PathRecord | None
) -> None:
    from rich.table import Table

    from cell.controller.progress import terminal_console

    console = terminal_console()
    from cell.correction.pipeline import analyse

    analysis = result.analysis
    sync, stats = analysis.sync, analysis.stats
    before_stats = analyse(previous).stats if previous is not None else None
    mm = 1e3
    console.print(
        f"run {record.run_id}, path {record.task_id!r} (correction {record.correction_pass}): "
        f"{len(record.samples)} samples from {record.tracker}, {analysis.deviation.n} on the "
        "machining part",
        soft_wrap=True,
    )
    line = (
        f"sync on the pause: motion at {sync.t0_s:.4f} s of the sensor's clock, fit residual "
        f"{sync.residual_m * mm:.3f} mm; noise in the pause σ = {analysis.noise_m * mm:.4f} mm"
    )
    if analysis.correlation is not None:
        c = analysis.correlation
        line += (
            f"; by correlation {1e3 * (c.t0_s - sync.t0_s):+.1f} ms from it "
            f"(residual {c.residual_m * mm:.3f} mm, correlation {c.correlation:.4f})"
        )
    console.print(line)
    console.print(
        f"error: mean x / y / z {stats.mean_m[0] * mm:+.3f} / {stats.mean_m[1] * mm:+.3f} / "
        f"{stats.mean_m[2] * mm:+.3f} mm, vector {stats.mean_norm_m * mm:.3f} mm; RMS "
        f"{stats.rms_m[0] * mm:.3f} / {stats.rms_m[1] * mm:.3f} / {stats.rms_m[2] * mm:.3f} mm"
    )
    if result.error.method == "zones":
        table = Table(title=f"zone regression (σ = {result.sigma_m * mm:.4f} mm)")
        for header in ("coordinate", "zones", "points per zone", "RMS", "RMS ≈ σ ± 0.01 mm"):
            table.add_column(header, justify="right")
        names = ("x", "y", "z", "rx", "ry", "rz")
        for name, zone in zip(names, result.error.zones, strict=False):
            unit, scale = ("mm", mm) if name in "xyz" else ("mrad", 1e3)
            table.add_row(
                name,
                str(zone.n_zones),
                str(zone.points_per_zone),
                f"{zone.rms * scale:.4f} {unit}",
                "met" if zone.met else "not met: the lowest RMS",
            )
        console.print(table)
    else:
        console.print("no smoothing: the raw error at each point's time (the naive mirror)")
    if before_stats is not None:
        gain = 1.0 - stats.mean_norm_m / before_stats.mean_norm_m
        console.print(
            f"gain of correction {record.correction_pass} (this run against the run before, "
            f"‖mean‖): {100 * gain:.1f} %"
        )
    if result.response is not None:
        rows = "; ".join(" ".join(f"{v:+.3f}" for v in row) for row in result.response)
        console.print(f"response identified from the two runs (tangent, normal, axis): {rows}")
    moved = result.moved_m
    import numpy as np

    distances = np.linalg.norm(moved, axis=1)
    console.print(
        f"wrote {out}: {result.program.n_points} points (as many as before), moved by "
        f"{distances.mean() * mm:.3f} mm on average, {distances.max() * mm:.3f} mm at most; "
        f"correction {record.correction_pass + 1}",
        soft_wrap=True,  # a file's path stays whole, to be copied
    )


def _export(record: PathRecord, result: Correction, krl: Path | None, rapid: Path | None) -> None:
    from cell.correction.export import to_krl, to_rapid

    T_world_base = record.T_world_base.to_pose()
    T_flange_tool = record.T_flange_P.to_pose()
    comment = f"{record.task_id}, correction {record.correction_pass + 1} from run {record.run_id}"
    if krl is not None:
        krl.write_text(
            to_krl(
                result.program, T_world_base, T_flange_tool, record.task_id, record.pause_s, comment
            ),
            encoding="utf-8",
        )
        print(f"wrote {krl}: KUKA KRL, {result.program.n_points} LIN")
    if rapid is not None:
        rapid.write_text(
            to_rapid(
                result.program,
                T_world_base,
                T_flange_tool,
                record.task_id,
                record.pause_s,
                comment=comment,
            ),
            encoding="utf-8",
        )
        print(f"wrote {rapid}: ABB RAPID, {result.program.n_points} MoveL")
