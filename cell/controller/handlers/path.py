"""``path`` and ``ballbar``: a tool path at a feed, corrected every 4 ms by the real-time loop.

The controller plans and commands; the loop runs in the robot agent's process, fed by the
tracker's stream (docs/realtime.md). A task moves the point to its path's start, arms the
loop there (``realtime_start`` with the calibrated T_world_base and T_flange_reflector),
lets it settle, commands the path (``move_path``, the path turned into the robot's base
frame), and disarms the loop, whose summary goes into the report. A run without
feed-forward leaves the backlash model it identified in the store (``reversal_model``);
``feed-forward="true"`` uses the latest one.

In a simulated cell a ballbar task adds what the ballbar read, as simulation truth: the
true tool ball's distance from the pivot, recorded from the robot agent's truth stream.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np

from cell.clients import DeviceError
from cell.controller.chain import Need, PointChain
from cell.controller.context import PlantState, truth_body
from cell.controller.errors import ControllerError
from cell.controller.handlers.base import ControllerHandler, robot_needs
from cell.geometry import Pose
from cell.path import ToolPath
from cell.pose_model import PoseModel
from cell.protocol import BallbarPolar, RealtimeStart, RealtimeSummary
from cell.report import BallbarReport, RealtimeReport
from cell.reversal import ReversalModel
from cell.tasks.path import BallbarTask, PathTask, RealtimeTask

__all__ = ["REVERSAL_MODEL", "BallbarHandler", "PathHandler"]

REVERSAL_MODEL = "reversal_model"
"""The store's name of the backlash model (`cell.reversal.ReversalModel`, in the detail)."""
SETTLE_S = 1.0
"""The loop corrects the robot at the path's start this long before the path begins."""


def _realtime_report(summary: RealtimeSummary) -> RealtimeReport:
    return RealtimeReport(
        cycles=summary.cycles,
        late_cycles=summary.late_cycles,
        stale_cycles=summary.stale_cycles,
        error_rms_m=summary.error_rms_m,
        error_p95_m=summary.error_p95_m,
        error_max_m=summary.error_max_m,
        latency_p50_s=summary.latency_s.get("p50"),
        stopped=summary.stopped,
    )


class _RealtimeHandler(ControllerHandler[RealtimeTask]):
    """What the path handlers share: arming the loop, running paths, keeping its figures."""

    def _model(self) -> ReversalModel | None:
        if not self.task.feed_forward:
            return None
        saved = self.ctx.store.latest_calibration(REVERSAL_MODEL)
        if saved is None:
            raise ControllerError(
                f'{self.task.label} has feed-forward="true" but the store holds no '
                f"{REVERSAL_MODEL}: run a path or ballbar task with the loop and without "
                "feed-forward first; it identifies the model from its own record",
                code="calibration",
            )
        return ReversalModel.model_validate(saved.detail)

    def _arm(self, chain: PointChain) -> None:
        task, ctx = self.task, self.ctx
        T_flange_reflector = chain.T_flange_P @ chain.T_reflector_P.inv()
        latest = ctx.clients.tracker.latest()
        target = latest.target if latest is not None and latest.target else "reflector"
        request = RealtimeStart(
            config=task.realtime_config(),
            T_world_base=PoseModel.from_pose(chain.T_world_base),
            T_flange_target=PoseModel.from_pose(T_flange_reflector),
            tracker=ctx.tracker_id.id,
            target=target,
            feed_forward=self._model(),
            record=not task.feed_forward,
        )
        ctx.clients.robot.realtime_start(request)

    def _disarm(self) -> None:
        summary = self.ctx.clients.robot.realtime_stop()
        self.realtime = _realtime_report(summary)
        if summary.identified is not None and summary.identified.events > 0:
            self.ctx.store.save_calibration(
                REVERSAL_MODEL,
                Pose.identity(),
                run_id=self.ctx.run_id,
                task_index=self.index,
                detail=summary.identified.model_dump(mode="json"),
            )
        if summary.stopped is not None:
            raise ControllerError(
                f"{self.task.label}: the real-time loop stopped the path: {summary.stopped}",
                code="stale",
            )

    def _to_start(self, chain: PointChain, path_world: ToolPath, speed_mps: float) -> None:
        start = chain.command(Pose.from_matrix(path_world.start_pose))
        self.ctx.clients.robot.move_j(start, speed_mps=speed_mps)

    def _follow(self, chain: PointChain, path_world: ToolPath, speed_mps: float) -> None:
        path_base = path_world.transformed(chain.T_base_world.matrix)
        self.ctx.clients.robot.move_path(path_base, chain.T_flange_P, speed_mps=speed_mps)

    def make_safe(self) -> None:
        if self.task.realtime != "off":
            with contextlib.suppress(DeviceError, ControllerError):
                self._disarm()


class PathHandler(_RealtimeHandler):
    """Follows a `PathTask`'s path under the real-time loop."""

    task: PathTask

    def prepare(self) -> None:
        self.ctx.relations.world_base()
        self._model()

    def needs(self, plant: PlantState) -> list[Need]:
        """Under the loop, what a compensated motion of the point rests on; without it, the
        base's relation (an uncompensated motion)."""
        if self.task.realtime == "off":
            return [Need("T_world_base")]
        return robot_needs(plant, self.task.point)

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        chain = ctx.chain(task.point, task.label)
        path = task.tool_path()
        self._to_start(chain, path, task.approach_speed_mps)
        yield
        if task.realtime == "off":
            self._follow(chain, path, task.speed_mps)
            return
        self._arm(chain)
        try:
            ctx.sleep(SETTLE_S)
            yield
            self._follow(chain, path, task.speed_mps)
            yield
        finally:
            if self.realtime is None:
                self._disarm()


class BallbarHandler(_RealtimeHandler):
    """Runs the seed's ballbar test; in simulation, adds the ballbar's reading (truth)."""

    task: BallbarTask

    def prepare(self) -> None:
        self.ctx.relations.world_base()
        self._model()

    def needs(self, plant: PlantState) -> list[Need]:
        """The tool ball is on the capto in the chuck: what a motion of the capto rests on
        (without the loop, the base's relation)."""
        if self.task.realtime == "off":
            return [Need("T_world_base")]
        return robot_needs(plant, "capto")

    def _pivot(self) -> np.ndarray:
        task = self.task
        if task.pose is not None:
            return np.array(task.pose.position_m)
        assert task.pivot is not None
        pose, _ = self.ctx.location(task.pivot)
        return pose.position

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        base = ctx.chain("capto", task.label)
        ball = Pose.from_translation([0.0, 0.0, -task.tool_length_m])
        # The tool ball, held in the flange's orientation: the circle's tool frame is the
        # flange's, turned as `BallbarTask.circle` says.
        T_flange_ball = Pose.from_translation((base.T_flange_P @ ball).position)
        T_flange_reflector = base.T_flange_P @ base.T_reflector_P.inv()
        chain = PointChain(
            point="capto",
            mount=base.mount,
            T_world_base=base.T_world_base,
            T_reflector_P=T_flange_reflector.inv() @ T_flange_ball,
            T_flange_P=T_flange_ball,
            sources=base.sources,
        )
        pivot = self._pivot()
        paths = [task.circle(pivot, chain.T_world_base, d) for d in task.directions()]
        self._to_start(chain, paths[0], task.approach_speed_mps)
        yield
        armed = task.realtime != "off"
        if armed:
            self._arm(chain)
        truth = ctx.truth
        body = truth_body("capto")
        readings: list[np.ndarray] = []
        try:
            if armed:
                ctx.sleep(SETTLE_S)
                yield
            for k, (path, direction) in enumerate(zip(paths, task.directions(), strict=True)):
                if k:
                    self._to_start(chain, path, task.approach_speed_mps)
                if truth is not None:
                    truth.record(body)
                self._follow(chain, path, task.speed_mps)
                if truth is not None:
                    balls = [(capto @ ball).position for capto in truth.recorded(body)]
                    readings += balls
                    self._publish_polar(balls, pivot, paths[0], direction)
                yield
                if k + 1 < len(paths):
                    ctx.sleep(task.pause_s)
                    yield
        finally:
            if readings:
                self.truth_ballbar = _ballbar_reading(np.array(readings), pivot, task.radius_m)
            if armed and self.realtime is None:
                self._disarm()

    def _publish_polar(
        self, balls: list[np.ndarray], pivot: np.ndarray, path: ToolPath, direction: float
    ) -> None:
        """Simulation truth for the dashboard's polar plot: deviation against the angle."""
        if len(balls) < 2:
            return
        points = np.array(balls) - pivot
        arc = path.segments[0]
        e1 = (arc.start - pivot) / np.linalg.norm(arc.start - pivot)
        e2 = np.cross(arc.normal, e1)  # type: ignore[union-attr]
        angles = np.arctan2(points @ e2, points @ e1)
        deviations = np.linalg.norm(points, axis=1) - self.task.radius_m
        step = max(1, math.ceil(len(points) / 4096))
        ctx = self.ctx
        ctx.events.publish(
            BallbarPolar(
                t_s=ctx.events.now(),
                run_id=ctx.run_id,
                task_id=ctx.task_id(self.index),
                radius_m=self.task.radius_m,
                direction="ccw" if direction > 0 else "cw",
                angles_rad=[float(a) for a in angles[::step]],
                deviations_m=[float(d) for d in deviations[::step]],
                rms_m=float(np.sqrt(np.mean(deviations**2))),
            )
        )


def _ballbar_reading(
    points: np.ndarray, pivot: np.ndarray, radius_m: float
) -> BallbarReport | None:
    """Simulation truth: the ballbar's deviations over the recorded true tool balls."""
    if len(points) < 10:
        return None
    deviations = np.linalg.norm(points - pivot, axis=1) - radius_m
    # best-fit circle in the plane of the points (Renishaw's radius)
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre)
    e1, e2 = vt[0], vt[1]
    xy = np.column_stack([(points - pivot) @ e1, (points - pivot) @ e2])
    A = np.column_stack([2.0 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    fitted = math.sqrt(max(c + cx * cx + cy * cy, 0.0))
    return BallbarReport(
        rms_m=float(np.sqrt(np.mean(deviations**2))),
        p95_m=float(np.percentile(np.abs(deviations), 95)),
        radius_error_m=fitted - radius_m,
        max_m=float(np.abs(deviations).max()),
        samples=len(deviations),
    )
