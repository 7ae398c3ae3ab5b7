"""``polyline``: a path from CAM, run as a program and measured (seed 002, 3.3.1).

The point goes to the first pose (MoveL at the approach speed); the spindle starts if the
task runs it; the tracker's (or CMM's) samples are recorded from the start of the pause;
the point stands still ``pause`` seconds, then the robot runs the whole path as one
program of blended linear moves at the feed (``move_path`` with the waypoints as a
`cell.path.ToolPath` polyline, its corners blended by `PATH_ZONE_M`, without the real-time
loop); the recording goes on half a second after the end. The record of the run
(`cell.correction.record.PathRecord`) goes to ``runs/<run>/path-<n>-<task>.json`` for
`cell correct`, the error along the path against its targets is published
(`PathDeviation`) and its mean vector is the task's residual.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

from cell.controller.chain import Need
from cell.controller.context import PlantState, truth_body
from cell.controller.handlers.base import ControllerHandler, residual_of, robot_needs
from cell.controller.motion import move_point
from cell.correction import CorrectionError
from cell.correction.pipeline import analyse
from cell.correction.record import PathRecord, PathSample
from cell.path import ToolPath
from cell.pose_model import PoseModel
from cell.protocol import PathDeviation
from cell.tasks.polyline import PATH_ZONE_M, PolylineTask

__all__ = ["PATH_ACCEL_MPS2", "PolylineHandler", "record_path"]

PATH_ACCEL_MPS2 = 2.0
"""The speed ramp at the path's start and end (the simulated controller's default)."""
AFTER_S = 0.5
"""The recording goes on this long after the path has ended."""
MAX_EVENT_SAMPLES = 400


def record_path(run_dir: Path, record: PathRecord) -> Path:
    """Write the record (atomically, readable by all) and return its path."""
    name = f"path-{record.task_index + 1}-{record.task_id}.json"
    path = run_dir / name
    run_dir.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(record.model_dump(mode="json")), encoding="utf-8")
    os.chmod(temporary, 0o644)
    os.replace(temporary, path)
    return path


class PolylineHandler(ControllerHandler[PolylineTask]):
    """Approach, pause, the path as one program, measured throughout and journaled."""

    def __init__(self, task: PolylineTask, index: int) -> None:
        super().__init__(task, index)
        self._spindle_on = False

    def prepare(self) -> None:
        self.ctx.relations.world_base()

    def needs(self, plant: PlantState) -> list[Need]:
        """The path is commanded and measured through the point's chain: the tracker (or
        CMM) cannot see T_reflector_P, whose error is where the cutter really went."""
        return robot_needs(plant, self.task.point)

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        chain = ctx.chain(task.point, task.label)
        poses = [p.pose.to_pose() for p in task.waypoints]
        targets = [p.pose.to_pose() for p in task.targets] or poses
        clients, settings = ctx.clients, ctx.settings
        move_point(ctx, chain, poses[0], speed_mps=task.approach_speed_mps)
        yield
        if task.spindle:
            clients.plc.spindle(True)
            self._spindle_on = True
            ctx.sleep(settings.spindle_spinup_s)
            yield
        path = ToolPath.polyline([pose.matrix for pose in poses], PATH_ZONE_M)
        length = path.length_m
        with clients.tracker.record() as recording:
            ctx.sleep(task.pause_s)
            clients.robot.move_path(
                path.transformed(chain.T_base_world.matrix),
                chain.T_flange_P,
                speed_mps=task.speed_mps,
                accel_mps2=PATH_ACCEL_MPS2,
                timeout_s=length / task.speed_mps + settings.motion_timeout_s,
            )
            ctx.sleep(AFTER_S)
            samples = recording.take()
        yield
        if self._spindle_on:
            clients.plc.spindle(False)
            self._spindle_on = False
        ok = [s for s in samples if s.status == "ok" and s.T_world_reflector is not None]
        sigma = next((s for s in reversed(ok) if s.sigma_position_m is not None), None)
        record = PathRecord(
            run_id=ctx.run_id,
            task_index=self.index,
            task_id=ctx.task_id(self.index),
            task_file=str(ctx.sequence.source),
            sourceline=task.sourceline,
            point=task.point,
            speed_mps=task.speed_mps,
            accel_mps2=PATH_ACCEL_MPS2,
            pause_s=task.pause_s,
            cut=task.cut,
            correction_pass=task.correction_pass,
            points=[PoseModel.from_pose(p) for p in poses],
            targets=[PoseModel.from_pose(p) for p in targets],
            T_world_base=PoseModel.from_pose(chain.T_world_base),
            T_flange_P=PoseModel.from_pose(chain.T_flange_P),
            T_reflector_P=PoseModel.from_pose(chain.T_reflector_P),
            tracker=str(ctx.tracker_id),
            sigma_position_m=sigma.sigma_position_m if sigma else None,
            sigma_rotation_rad=sigma.sigma_rotation_rad if sigma else None,
            samples=[PathSample(t_s=s.t_s, T_world_reflector=s.T_world_reflector) for s in ok],
            rejected=len(samples) - len(ok) + recording.garbled + recording.overflowed,
        )
        journaled = record_path(ctx.store.run_dir(ctx.run_id), record)
        self._report(record, journaled)
        self.truth_residual = ctx.truth_residual(poses[-1], truth_body(task.point))
        yield

    def _report(self, record: PathRecord, path: Path) -> None:
        """The error along the path: the task's residual, an event, a line in the log."""
        ctx = self.ctx
        try:
            analysis = analyse(record)
        except CorrectionError as exc:
            ctx.note(f"path recorded in {path}, but not analysed: {exc}", self.index, "warning")
            return
        stats = analysis.stats
        self.residual = residual_of(stats.mean_norm_m, 0.0)
        step = max(1, analysis.deviation.n // MAX_EVENT_SAMPLES)
        k, f = analysis.program.segment_at(analysis.deviation.t_s[::step])
        target_arc = analysis.target.arc_m
        arc = target_arc[k] + f * (target_arc[k + 1] - target_arc[k])
        errors = analysis.deviation.position_m[::step]
        ctx.events.publish(
            PathDeviation(
                t_s=ctx.events.now(),
                run_id=ctx.run_id,
                task_id=record.task_id,
                point=record.point,
                correction_pass=record.correction_pass,
                arc_m=[float(a) for a in arc],
                error_m=[(float(e[0]), float(e[1]), float(e[2])) for e in errors],
            )
        )
        ctx.note(
            f"path {record.task_id}: {len(record.samples)} samples in {path.name}; mean error "
            f"{stats.mean_norm_m * 1e3:.3f} mm (x {stats.mean_m[0] * 1e3:+.3f}, "
            f"y {stats.mean_m[1] * 1e3:+.3f}, z {stats.mean_m[2] * 1e3:+.3f}), RMS "
            f"{stats.rms_norm_m * 1e3:.3f} mm; synchronised on the pause to "
            f"{analysis.sync.residual_m * 1e3:.3f} mm",
            self.index,
        )

    def make_safe(self) -> None:
        if self._spindle_on:
            try:
                self.ctx.clients.plc.spindle(False)
            finally:
                self._spindle_on = False
