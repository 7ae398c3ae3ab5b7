"""The dashboard: bus arrivals in, Rerun scene, plots and task log out.

`Dashboard` turns decoded messages into Rerun logs and keeps what it needs to
draw one message in the light of the others (where the robot base is, which
module a task moves, where the beam was before it broke). `run_dashboard`
drives it from an `Ingest` until asked to stop, then drains what is still
arriving. Nothing here commands a device.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from cell import protocol as p
from cell.bus import Bus
from cell.dashboard import scene, series
from cell.dashboard.ingest import Arrival, Ingest
from cell.dashboard.layout import CellLayout
from cell.dashboard.timeline import LogLine, RunTimeline
from cell.geometry import Pose
from cell.kinematics import SerialArm
from cell.robots import robot_model

__all__ = ["Dashboard", "DashboardStats", "run_dashboard"]

STATUS = "/status"
LOG = "/log"
TIMELINE = "time"
"""The Rerun timeline: wall-clock arrival time at the dashboard, one clock for every source."""

_JOINTS_UNCHANGED_RAD = 1e-7


@dataclass
class DashboardStats:
    """Counts since start, for the log and for `cell bench dashboard`."""

    events: int = 0
    states: int = 0
    decode_errors: int = 0
    dropped: int = 0


@dataclass
class _Robot:
    joints: tuple[float, ...] | None = None
    T_base_flange: Pose | None = None
    label: str = ""


@dataclass
class _Modules:
    poses: dict[str, Pose] = field(default_factory=dict)
    states: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class _Hole:
    measured_m: tuple[float, float, float]
    error_m: float
    tolerance_m: float
    diameter_m: float


class Dashboard:
    """Logs the cell's messages to one Rerun recording.

    Call `handle` for each FIFO arrival and `handle_states` once per frame;
    both set the Rerun time to the arrival time first. ``arm`` draws the robot
    from its joints (the nominal IRB4400 by default).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        layout: CellLayout,
        *,
        arm: SerialArm | None = None,
        sim_truth: bool = True,
    ) -> None:
        self.rec = rec
        self.layout = layout
        self.arm = arm or robot_model(layout.robot_spec)
        self.sim_truth = sim_truth
        self.timeline = RunTimeline()
        self.stats = DashboardStats()
        self.T_world_base = layout.T_world_base or Pose.identity()
        self._base_source = "nominal" if layout.T_world_base is not None else "unknown"
        self._robot = _Robot()
        self._modules = _Modules(
            poses={m.id: m.T_world_capto for m in layout.modules if m.T_world_capto is not None}
        )
        self._reflector_m: np.ndarray | None = None
        self._holes: dict[str, _Hole] = {}
        self._tolerance_m: dict[str, float] = {}
        self._convergence: series.Convergence | None = None
        self._warned: set[str] = set()
        self._status_text = ""
        self._frame = scene.FrameLog(rec)
        self._plc_text = ""

    # -- set-up -------------------------------------------------------------------------
    def start(self, t_wall: float | None = None) -> None:
        """Draw the nominal cell and the empty plots."""
        self._time(time.time() if t_wall is None else t_wall)
        scene.log_cell(self.rec, self._frame, self.layout)
        series.log_styles(self.rec)
        series.log_path_styles(self.rec)
        self._log_base()
        self._log_status()

    def _time(self, t_wall: float) -> None:
        self.rec.set_time(TIMELINE, timestamp=t_wall)

    @property
    def finished(self) -> bool:
        """A run was seen to its end (completed, failed or aborted)."""
        return self.timeline.status in ("completed", "failed", "aborted")

    # -- FIFO arrivals ------------------------------------------------------------------
    def handle(self, arrival: Arrival) -> None:
        """One event, e-stop, device event or liveliness change."""
        self._time(arrival.t_wall)
        self.stats.events += 1
        try:
            if arrival.channel == "controller":
                event = p.decode_controller_event(
                    arrival.payload, key=arrival.key, reader="dashboard"
                )
                self._lines(self.timeline.on_event(event))
                self._on_controller_event(event)
            elif arrival.channel == "device_event":
                device = p.describe_source(arrival.key)
                message = p.decode(arrival.payload, p.DeviceEvent, key=arrival.key)
                self._lines(self.timeline.on_device_event(device, message))
            elif arrival.channel == "estop":
                estop = p.decode(arrival.payload, p.EStop, key=arrival.key)
                self._lines(self.timeline.on_estop(estop))
            elif arrival.channel == "alive":
                alive = p.parse_key(arrival.key).device
                if alive is not None and alive.kind != "dashboard":
                    self._lines(self.timeline.on_presence(alive, arrival.appeared))
        except ValueError as exc:  # DecodeError and keys outside the tree
            self._decode_error(arrival.key, exc)
        self._log_status()

    def _on_controller_event(self, event: p.ControllerEventModel | p.UnknownEvent) -> None:
        match event:
            case p.RunStarted():
                self.T_world_base = event.T_world_base.to_pose()
                self._base_source = (
                    "nominal" if event.calibration == "nominal" else event.calibration
                )
                self._log_base()
                if event.T_flange_reflector is not None:
                    self._log_reflector(event.T_flange_reflector.to_pose(), event.calibration)
            case p.CompensationIteration():
                self._on_iteration(event)
            case p.PoseSaved():
                self._on_pose_saved(event)
            case p.DeviationSample():
                series.log_drilling(self.rec, event.B.to_pose(), event.L.to_pose())
            case p.HoleDrilled():
                self._on_hole(event)
            case p.PathDeviation():
                series.log_path_deviation(
                    self.rec, event.task_id, event.correction_pass, event.arc_m, event.error_m
                )
            case p.BallbarPolar():
                if self.sim_truth:
                    series.log_ballbar(
                        self.rec,
                        event.direction,
                        event.radius_m,
                        event.angles_rad,
                        event.deviations_m,
                        event.rms_m,
                    )
            case _:
                pass

    def _on_iteration(self, event: p.CompensationIteration) -> None:
        B, L, R, S = (m.to_pose() for m in (event.B, event.L, event.R, event.S))
        if self._convergence is None or self._convergence.task_id != event.task_id:
            self._convergence = series.Convergence(event.task_id)
        self._convergence.add(
            event.iteration,
            event.eps_p_m,
            event.eps_r_rad,
            event.tolerance_position_m or series.DEFAULT_TOLERANCE_POSITION_M,
            event.tolerance_rotation_rad or series.DEFAULT_TOLERANCE_ROTATION_RAD,
        )
        series.log_convergence(self.rec, self._convergence)
        series.log_iteration(
            self.rec,
            B,
            L,
            R,
            S,
            event.eps_p_m,
            event.eps_r_rad,
            event.tolerance_position_m,
            event.tolerance_rotation_rad,
        )
        if event.tolerance_position_m is not None:
            self._tolerance_m[event.task_id] = event.tolerance_position_m
        labels = {"B": "B reference", "L": "L measured", "R": "R reported", "S": "S steer"}
        for name, pose in zip("BLRS", (B, L, R, S), strict=True):
            self._frame(
                f"{scene.COMPENSATION}/{name}",
                pose,
                f"{labels[name]} ({event.point})",
                scene.FRAME_COLOURS[name],
                show_label=False,
            )
        gap = B.position - L.position
        within = "within" if event.within_tolerance else "outside"
        self.rec.log(
            f"{scene.COMPENSATION}/error",
            rr.Arrows3D(
                origins=[L.position],
                vectors=[gap * scene.ERROR_MAGNIFICATION],
                colors=[scene.GREEN if event.within_tolerance else scene.RED],
                labels=[
                    f"ε_p {event.eps_p_m * 1e6:.1f} µm, ε_r {event.eps_r_rad * 1e6:.0f} µrad "
                    f"({within} tolerance; B − L ×{scene.ERROR_MAGNIFICATION:g})"
                ],
            ),
        )
        if self._robot.T_base_flange is not None:
            T_world_flange = self.T_world_base @ self._robot.T_base_flange
            T_flange_point = T_world_flange.inv() @ R
            label = f"tool: {event.point}"
            self._frame(scene.TOOL, T_flange_point, label, scene.PURPLE, show_label=False)
        task = self.timeline.tasks.get(event.task_id)
        module = self.layout.module(task.subject) if task and task.subject else None
        if module is not None and task is not None and task.kind == "adjust":
            # The module rides on the robot: its capto is where the tracker sees P.
            self._modules.poses[module.id] = L
            self._frame(
                f"{scene.module_path(module.id)}/reference",
                B,
                f"{module.id} reference (B)",
                scene.BLUE,
                show_label=False,
            )
            self._log_module(module.id)

    def _on_pose_saved(self, event: p.PoseSaved) -> None:
        pose = event.pose.to_pose()
        if event.kind == "calibration" and event.name == "T_world_base":
            self.T_world_base = pose
            self._base_source = f"calibrated in {event.task_id}"
            self._log_base()
        elif event.kind == "calibration" and event.name == "T_flange_reflector":
            self._log_reflector(pose, f"calibrated in {event.task_id}")
        elif event.kind == "location" and event.subject is not None:
            module = self.layout.module(event.subject)
            if module is not None:
                self._modules.poses[module.id] = pose
                self._frame(
                    f"{scene.module_path(module.id)}/probed",
                    pose,
                    f"{module.id} probed ({event.name})",
                    scene.AMBER,
                    show_label=False,
                )
                self._log_module(module.id)
            elif event.subject == self.layout.drill_frame:
                frame = self.layout.frame_from_capto(pose)
                if frame is not None:
                    label = f"{event.subject} probed ({event.name})"
                    self._frame(scene.DRILL_FRAME, frame, label, scene.AMBER)

    def _on_hole(self, event: p.HoleDrilled) -> None:
        tolerance = self._tolerance_m.get(event.task_id, series.DEFAULT_TOLERANCE_POSITION_M)
        planned = self.layout.hole(event.hole)
        diameter = planned.diameter_m if planned is not None else 6e-3
        self._holes[event.hole] = _Hole(event.measured_m, event.error_m, tolerance, diameter)
        holes = self._holes
        self.rec.log(
            scene.HOLES_DRILLED,
            rr.Points3D(
                [[h.measured_m[0], h.measured_m[1], -0.001] for h in holes.values()],
                radii=[h.diameter_m / 2 for h in holes.values()],
                colors=[scene.error_colour(h.error_m, h.tolerance_m) for h in holes.values()],
                labels=[f"{name} {h.error_m * 1e6:.0f} µm" for name, h in holes.items()],
            ),
        )

    # -- states -------------------------------------------------------------------------
    def handle_states(self, states: dict[str, tuple[bytes, float]]) -> None:
        """The newest payload per state key since the last frame."""
        for key, (payload, t_wall) in states.items():
            self._time(t_wall)
            self.stats.states += 1
            try:
                parsed = p.parse_key(key)
                if parsed.channel == "sim" and parsed.body is not None:
                    if self.sim_truth:
                        truth = p.decode(payload, p.BodyPose, key=key)
                        self._frame(
                            scene.truth_path(truth.body),
                            truth.T_world_body.to_pose(),
                            f"sim truth: {truth.body}",
                            scene.WHITE,
                            show_label=False,
                        )
                    continue
                device = parsed.device
                if parsed.channel == "realtime":
                    loop = p.decode(payload, p.RealtimeState, key=key)
                    series.log_realtime(self.rec, loop.error_m, loop.correction_m, loop.override)
                    continue
                if parsed.channel != "state" or device is None:
                    continue
                message = p.decode(payload, p.STATE_MODELS[device.kind], key=key)
                self._on_state(device, message)
            except ValueError as exc:
                self._decode_error(key, exc)
        self._log_status()

    def _on_state(self, device: p.DeviceId, message: p.StreamMessage) -> None:
        match message:
            case p.RobotState():
                self._on_robot(device, message)
            case p.TrackerSample():
                self._on_tracker(device, message)
            case p.ModuleState():
                state = f"{'locked' if message.locked else 'unlocked'}"
                if message.docked:
                    state = f"docked, {state}"
                if self._modules.states.get(message.id) != state:
                    self._modules.states[message.id] = state
                    self._log_module(message.id)
            case p.ProcessImage():
                on = ", ".join(name for name, value in sorted(message.outputs.items()) if value)
                bus = "EtherCAT OK" if message.bus_ok else "EtherCAT NOT OK"
                wc = f"WC {message.working_counter}/{message.expected_working_counter}"
                self._plc_text = f"{device}: {bus} ({wc}); outputs on: {on or 'none'}"
            case _:
                pass

    def _on_robot(self, device: p.DeviceId, state: p.RobotState) -> None:
        joints = tuple(state.joints_rad)
        label = f"{device}" + (f" FAULT: {state.fault}" if state.fault else "")
        label += " moving" if state.moving else ""
        previous = self._robot.joints
        if (
            previous is not None
            and label == self._robot.label
            and max(abs(a - b) for a, b in zip(joints, previous, strict=True))
            < _JOINTS_UNCHANGED_RAD
        ):
            return
        T_base_flange = state.T_base_flange.to_pose()
        self._robot = _Robot(joints, T_base_flange, label)
        colour = scene.RED if state.fault else (scene.AMBER if state.moving else scene.GREY)
        scene.log_robot(self.rec, self.arm, joints, T_base_flange, label, colour)

    def _on_tracker(self, device: p.DeviceId, sample: p.TrackerSample) -> None:
        ok = sample.status == "ok"
        self._lines(self.timeline.on_beam(str(device), sample.status, sample.target))
        if ok and sample.position is not None:
            self._reflector_m = np.asarray(sample.position, dtype=float)
            if sample.T_world_reflector is not None:
                self._frame(
                    scene.TARGET,
                    sample.T_world_reflector.to_pose(),
                    f"{sample.target} measured",
                    scene.GREEN,
                    show_label=False,
                )
            else:
                self._frame(
                    scene.TARGET,
                    Pose.from_translation(self._reflector_m),
                    f"{sample.target} measured (3DOF)",
                    scene.GREEN,
                    show_label=False,
                )
        label = f"{sample.target}" if ok else f"{sample.target}: {sample.status.replace('_', ' ')}"
        scene.log_beam(self.rec, self._reflector_m, ok, label)

    # -- helpers ------------------------------------------------------------------------
    def _log_base(self) -> None:
        self.rec.log(
            scene.ROBOT,
            scene.transform(self.T_world_base),
            rr.TransformAxes3D(scene.AXIS_LENGTH_M * 3),
            rr.Points3D(
                [[0.0, 0.0, 0.0]],
                radii=0.01,
                colors=[scene.GREY],
                labels=[f"robot {self.layout.robot} base ({self._base_source})"],
            ),
        )

    def _log_reflector(self, T_flange_reflector: Pose, source: str) -> None:
        self._frame(
            scene.REFLECTOR,
            T_flange_reflector,
            f"reflector ({source})",
            scene.GREEN,
            show_label=False,
        )

    def _log_module(self, module_id: str) -> None:
        module = self.layout.module(module_id)
        if module is None:
            return
        state = self._modules.states.get(module_id, "state unknown")
        scene.log_module_body(self.rec, module, self._modules.poses.get(module_id), state)

    def _lines(self, lines: list[LogLine]) -> None:
        for line in lines:
            self.rec.log(f"{LOG}/{line.log}", rr.TextLog(line.text, level=line.level))

    def _decode_error(self, key: str, exc: Exception) -> None:
        self.stats.decode_errors += 1
        if key in self._warned:
            return
        self._warned.add(key)
        self._lines([LogLine("devices", "WARN", f"cannot read {key}: {exc}")])

    def _log_status(self) -> None:
        text = self.timeline.status_markdown()
        if self._plc_text:
            text += f"\nPLC {self._plc_text}\n"
        if text != self._status_text:
            self._status_text = text
            self.rec.log(STATUS, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    def note_dropped(self, dropped: int) -> None:
        """Report events the FIFO had to drop (the dashboard fell far behind)."""
        self.stats.dropped += dropped
        text = f"the dashboard fell behind and dropped {dropped} event(s)"
        self._lines([LogLine("devices", "ERROR", text)])


def run_dashboard(
    bus: Bus,
    dashboard: Dashboard,
    stop: threading.Event,
    *,
    name: str = "dashboard",
    rate_hz: float = 20.0,
    linger_s: float = 1.0,
    on_ready: Callable[[str], None] | None = None,
) -> DashboardStats:
    """Subscribe, draw until ``stop`` is set, then drain and return the counts.

    ``on_ready(token_key)`` is called once every subscription is declared and
    the liveliness token is up. After ``stop``, events keep being drained for
    up to ``linger_s`` until the run's `RunFinished` is in (events of one
    publisher arrive in order, so nothing before it is missing), then it returns.
    The recording itself is not closed here.
    """
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    period = 1.0 / rate_hz
    with Ingest(bus, name, sim_truth=dashboard.sim_truth) as ingest:
        dashboard.start()
        if on_ready is not None:
            on_ready(ingest.token_key)
        next_frame = time.monotonic()
        while not stop.is_set():
            for arrival in ingest.events(min(next_frame - time.monotonic(), period)):
                dashboard.handle(arrival)
            now = time.monotonic()
            if now >= next_frame:
                dashboard.handle_states(ingest.states())
                if dropped := ingest.take_dropped():
                    dashboard.note_dropped(dropped)
                next_frame = max(next_frame + period, now)
        deadline = time.monotonic() + linger_s
        while True:
            for arrival in ingest.events(0.0 if dashboard.finished else 0.02):
                dashboard.handle(arrival)
            if dashboard.finished or time.monotonic() >= deadline:
                break
        dashboard.handle_states(ingest.states())
        for arrival in ingest.events(0.0):
            dashboard.handle(arrival)
    return dashboard.stats
