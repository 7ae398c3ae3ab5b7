"""``drill``: the bushing to the hole through the tracker, pre-pressure, spindle and feed through
the PLC with the tracker watching the feed, and the retract (thesis 6.2, 8.3)."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np

from cell.clients import DeviceError
from cell.controller.chain import Need, PointChain
from cell.controller.context import PlantState
from cell.controller.errors import ControllerError, MeasurementError, PlantError
from cell.controller.handlers.base import ControllerHandler, mount_of, robot_needs
from cell.controller.handlers.compensated import compensated
from cell.controller.measure import measure_reflector
from cell.controller.motion import move_point_by
from cell.geometry import Pose, mean_pose, pose_error
from cell.pose_model import PoseModel
from cell.protocol import DeviationSample, HoleDrilled
from cell.tasks.core import DrillTask
from cell.tasks.references import DrillFrame, Hole

CLEARANCE_M = 1e-4
"""Without pre-pressure the bushing stops this far above the plate (thesis 8.3, test one)."""

SEARCH_M = 2.5e-3
"""Contact with the plate is searched this far before and beyond its nominal surface: the
bushing's uncalibrated offset (sleeve screwed by hand, thesis 6.2) is about a millimetre."""

CREEP_STEP_M = 2.5e-4
"""Step of the search; less than the pressure foot's travel before its sensor closes."""

SMOOTHING_SAMPLES = 10
"""The feed's deviation is taken from the mean of the last samples (0.1 s at 100 Hz): a
single 6DOF sample's orientation noise (±0.02° 2σ, thesis table 5.5) is ±0.1 mm at the
bushing 0.3 m from the reflector, which alone would trip ``max-deviation``."""

STALE_SAMPLE_S = 0.5
"""No new tracker sample for this long during the feed is a stale measurement."""


class DrillHandler(ControllerHandler[DrillTask]):
    """Drills one hole of a drill frame.

    The target is T_world_hole = T_world_frame · T_frame_hole, with the frame relocated by
    a probe of its capto when ``located-by`` is given: T_world_frame = T_world_capto ·
    T_capto_frame, the drill frame's calibration (eq. 6.14, ``calibrate-frame``), or CAD's
    ``<capto>``. The bushing is T_reflector_bushing calibrated for the hole's depth (eq.
    6.9, ``calibrate-bushing``: thesis 6.2, the sleeve is set for the depth). The loop brings the
    bushing to the stand-off on the hole's axis, arriving along that axis from
    ``approach_clearance_m`` further back. With pre-pressure, straight MoveLs along
    the axis then search the plate: quickly to `SEARCH_M` before its nominal surface, then
    in `CREEP_STEP_M` steps until the PLC's pre-pressure sensor closes, then ``press``
    further. Without pre-pressure the bushing stops `CLEARANCE_M` short of the nominal
    surface, and the PLC, which feeds only under pre-pressure, refuses the feed.
    While the drill feeds, every new tracker sample gives the bushing's pose through
    T_reflector_bushing (a mean of the last `SMOOTHING_SAMPLES`); its deviation from the
    pose at the start of the feed is published (thesis figs. 8.4-8.5) and stops the feed
    beyond ``max-deviation``. Then the feed stops, the drill retracts, the spindle stops
    and the bushing backs off.
    """

    _feed_positions: list[np.ndarray] | None = None

    def prepare(self) -> None:
        relations = self.ctx.relations
        relations.world_base()
        frame = self.ctx.sequence.references.drill_frame(self.task.frame)
        if frame is None or frame.hole(self.task.hole) is None:
            raise ControllerError(
                f"{self.task.label}: no hole {self.task.hole!r} in drill frame {self.task.frame!r} "
                "of the task file's <references>"
            )
        if relations.find("T_reflector_bushing") is None:
            relations.get("T_capto_bushing")

    def _hole(self) -> tuple[DrillFrame, Hole]:
        frame = self.ctx.sequence.references.drill_frame(self.task.frame)
        assert frame is not None  # prepare made sure
        hole = frame.hole(self.task.hole)
        assert hole is not None
        return frame, hole

    def needs(self, plant: PlantState) -> list[Need]:
        _, hole = self._hole()
        needs = robot_needs(plant)
        needs.append(Need("T_reflector_bushing", mount=mount_of(plant), depth_m=hole.depth_m))
        if self.task.located_by is not None:
            needs.append(Need("T_capto_frame", frame=self.task.frame))
        return needs

    def hole_pose(self) -> Pose:
        task, ctx = self.task, self.ctx
        frame = ctx.sequence.references.drill_frame(task.frame)
        assert frame is not None
        hole = frame.hole(task.hole)
        assert hole is not None
        T_world_frame = None
        if task.located_by is not None:
            T_world_capto, _ = ctx.location(task.located_by)
            capto_frame = ctx.relations.capto_frame(task.frame, frame.capto)
            if capto_frame is None:
                raise ControllerError(
                    f"{task.label} locates frame {task.frame!r} by {task.located_by!r}, but "
                    "T_capto_frame is unknown: calibrate it (calibrate-frame) or give CAD's "
                    "<capto> in the <drill-frame>",
                    code="missing_relation",
                )
            T_world_frame = T_world_capto @ capto_frame.pose  # thesis eq. 6.14
        return frame.T_world_hole(hole, T_world_frame)

    def steps(self) -> Iterator[None]:
        task, ctx = self.task, self.ctx
        plc, settings = ctx.clients.plc, ctx.settings
        if ctx.plant.tool == "none":
            raise ControllerError(
                f"{task.label} needs the drill in the chuck, but a message removed it: mount "
                "it with a message before this task",
                code="tool",
            )
        T_world_hole = self.hole_pose()
        _, hole = self._hole()
        chain = ctx.relations.chain(
            "bushing", ctx.reflector_mount(task.label), depth_m=hole.depth_m
        )
        standoff = T_world_hole @ Pose.from_translation([0.0, 0.0, -task.standoff_m])
        back = Pose.from_translation([0.0, 0.0, -settings.approach_clearance_m])
        yield from compensated(
            self, standoff, chain, speed_mps=task.speed_mps, truth="bushing", via=back
        )
        speed = min(settings.approach_speed_mps, task.speed_mps)
        if task.prepressure:
            yield from self._press(chain, speed)
        else:
            along = Pose.from_translation([0.0, 0.0, task.standoff_m - CLEARANCE_M])
            move_point_by(ctx, chain, along, speed_mps=speed)
        yield
        start = measure_reflector(
            ctx, self.index, settle_s=task.settle_s, window_s=ctx.window(task)
        )
        T_world_bushing_0 = chain.measured(start.T_world_reflector)
        plc.spindle(True)
        ctx.sleep(settings.spindle_spinup_s)
        plc.feed(True)
        yield
        yield from self._feed(chain.T_reflector_P, T_world_bushing_0)
        self._publish_hole(T_world_hole)
        plc.feed(False)
        plc.wait_input("depth_reached", False, timeout_s=settings.plant_timeout_s)
        plc.spindle(False)
        yield
        move_point_by(
            ctx, chain, Pose.from_translation([0.0, 0.0, -task.retract_m]), speed_mps=task.speed_mps
        )
        if ctx.truth is not None:
            holes = [h for h in ctx.truth.holes() if h.hole_id == task.hole]
            if holes and holes[-1].position_error_m is not None:
                self.truth_hole_position_error_m = holes[-1].position_error_m
        yield

    def _press(self, chain: PointChain, speed_mps: float) -> Iterator[None]:
        """Search the plate along the bushing's axis until the pre-pressure sensor closes."""
        task, ctx = self.task, self.ctx
        plc = ctx.clients.plc
        move_point_by(
            ctx,
            chain,
            Pose.from_translation([0.0, 0.0, task.standoff_m - SEARCH_M]),
            speed_mps=task.speed_mps,
        )
        yield
        travel = 0.0
        while not plc.image().inputs.get("pre_pressure", False):
            if travel >= 2 * SEARCH_M:
                raise PlantError(
                    f"{task.label}: no pre-pressure within ±{SEARCH_M * 1e3:g} mm of the plate's "
                    "nominal surface: check the drill frame's location and the bushing's offset "
                    "(T_capto_bushing)",
                    code="no_contact",
                )
            move_point_by(
                ctx, chain, Pose.from_translation([0.0, 0.0, CREEP_STEP_M]), speed_mps=speed_mps
            )
            travel += CREEP_STEP_M
            yield
        move_point_by(
            ctx, chain, Pose.from_translation([0.0, 0.0, task.press_m]), speed_mps=speed_mps
        )
        plc.wait_input("pre_pressure", True, timeout_s=ctx.settings.plant_timeout_s)
        self.feedback_message = (
            f"pressed: contact {travel - SEARCH_M:+.4f} m from the nominal surface"
        )

    def _feed(self, T_reflector_bushing: Pose, T_world_bushing_0: Pose) -> Iterator[None]:
        """Watch the feed until depth is reached; publish the bushing's deviation."""
        task, ctx = self.task, self.ctx
        plc, tracker, settings = ctx.clients.plc, ctx.clients.tracker, ctx.settings
        clock = ctx.clock
        started = last_new = clock.now()
        last_seq: int | None = None
        worst = 0.0
        recent: deque[Pose] = deque(maxlen=SMOOTHING_SAMPLES)
        B0 = PoseModel.from_pose(T_world_bushing_0)
        positions = self._feed_positions = []
        while True:
            ctx.sleep(settings.drill_sample_period_s)
            now = clock.now()
            if plc.image().inputs.get("depth_reached", False):
                break
            if now - started > task.feed_timeout_s:
                raise ControllerError(
                    f"{task.label}: depth not reached within {task.feed_timeout_s:g} s of feed; "
                    "check the drill's air supply and the bit",
                    code="deadline",
                )
            sample = tracker.latest()
            if sample is None or sample.seq == last_seq:
                if now - last_new > STALE_SAMPLE_S:
                    raise MeasurementError(
                        f"{task.label}: no new tracker sample for {STALE_SAMPLE_S:g} s during the "
                        "feed; the feed was stopped because it is no longer watched",
                        code="stale",
                    )
                continue
            last_seq, last_new = sample.seq, now
            if sample.status != "ok" or sample.T_world_reflector is None:
                raise MeasurementError(
                    f"{task.label}: the tracker lost the reflector during the feed "
                    f"({sample.status}); the feed was stopped because it is no longer watched",
                    code="beam_broken",
                )
            recent.append(sample.T_world_reflector.to_pose())
            T_world_bushing = mean_pose(list(recent)) @ T_reflector_bushing
            error = pose_error(T_world_bushing_0, T_world_bushing)
            worst = max(worst, error.position_m)
            ctx.events.publish(
                DeviationSample(
                    t_s=ctx.events.now(),
                    run_id=ctx.run_id,
                    task_id=ctx.task_id(self.index),
                    point="bushing",
                    phase="feed",
                    B=B0,
                    L=PoseModel.from_pose(T_world_bushing),
                )
            )
            positions.append(T_world_bushing.position.copy())
            if error.position_m > task.max_deviation_m:
                raise ControllerError(
                    f"{task.label}: the bushing moved {error.position_m * 1e3:.3f} mm during the "
                    f"feed, more than max-deviation {task.max_deviation_m * 1e3:g} mm; the feed "
                    "was stopped (thesis 8.3: press the bushing on the plate)",
                    code="deviation",
                )
            self.feedback_message = f"feeding, deviation {error.position_m * 1e6:.0f} µm"
            yield
        self.feedback_message = f"depth reached; largest deviation {worst * 1e6:.0f} µm"

    def _publish_hole(self, T_world_hole: Pose) -> None:
        """The hole as drilled, measured: the bushing's mean position during the feed."""
        task, ctx = self.task, self.ctx
        frame = ctx.sequence.references.drill_frame(task.frame)
        assert frame is not None
        hole = frame.hole(task.hole)
        assert hole is not None
        T_frame_world = (T_world_hole @ hole.pose.to_pose().inv()).inv()
        positions = self._feed_positions or [T_world_hole.position]
        measured = T_frame_world.apply(np.mean(positions, axis=0))
        planned = hole.pose.position_m
        ctx.events.publish(
            HoleDrilled(
                t_s=ctx.events.now(),
                run_id=ctx.run_id,
                task_id=ctx.task_id(self.index),
                frame=task.frame,
                hole=task.hole,
                planned_m=(float(planned[0]), float(planned[1]), float(planned[2])),
                measured_m=(float(measured[0]), float(measured[1]), float(measured[2])),
                depth_m=hole.depth_m,
            )
        )

    def make_safe(self) -> None:
        plc = self.ctx.clients.plc
        for action in (lambda: plc.feed(False), lambda: plc.spindle(False)):
            try:
                action()
            except DeviceError as exc:
                self.ctx.note(f"could not stop the drill: {exc}", self.index, level="warning")
