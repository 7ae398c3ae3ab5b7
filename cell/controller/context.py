"""What every controller task handler works with: devices, frames, store, events, plant state."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from cell.clients.errors import DeviceError
from cell.controller.chain import REFLECTOR_MOUNTS, PointChain, Relations
from cell.controller.clock import Clock
from cell.controller.errors import ControllerError
from cell.controller.events import Events
from cell.geometry import Pose, pose_error
from cell.pose_model import PoseModel
from cell.protocol import ControllerNote, DeviceFault, DeviceId, PoseSaved
from cell.report import Residual
from cell.tasks.model import CompensatedTask
from cell.tasks.plant import SimAction
from cell.tasks.sequence import TaskSequence
from cell.uncertainty import TrackerModel, choose_window, datasheet

if TYPE_CHECKING:
    from cell.clients import CellClients
    from cell.controller.watchdog import Watchdog
    from cell.learning.feedforward import Feedforward
    from cell.operator import Operator
    from cell.simtruth import TruthMonitor
    from cell.store import SavedPose, Store

log = logging.getLogger(__name__)

REFLECTOR = "reflector"
"""The 6DOF reflector's name as the tracker and the simulation's operator know it."""


class ControllerSettings(BaseModel):
    """Timeouts and plant timings that task files do not state."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    device_timeout_s: float = Field(5.0, gt=0.0, description="a reply beyond the work itself")
    motion_timeout_s: float = Field(120.0, gt=0.0, description="longest single motion")
    reacquire_timeout_s: float = Field(
        10.0, gt=0.0, description="wait for the beam after a break before failing"
    )
    plant_timeout_s: float = Field(3.0, gt=0.0, description="chuck, brakes and their sensors")
    chuck_open_s: float = Field(
        0.6, ge=0.0, description="wait after releasing the chuck: it has no open sensor"
    )
    spindle_spinup_s: float = Field(
        1.5, ge=0.0, description="wait before the feed: the PLC refuses a slow spindle"
    )
    approach_clearance_m: float = Field(
        0.1,
        ge=0.0,
        description="docking and drilling arrive along the tool axis from this far back",
    )
    approach_speed_mps: float = Field(
        0.005, gt=0.0, description="the drill's last millimetres onto the plate"
    )
    soft_servo_docking: bool = Field(
        True,
        description="clamp a module under soft servo (SoftAct, thesis app. A), so the robot "
        "rather than the locked module takes up the misalignment and eq. 6.19 sees the "
        "module where it was probed (cell bench clamp: 185 → 10 µm, 1.8 → 0.6 mrad)",
    )
    drill_sample_period_s: float = Field(
        0.02, gt=0.0, description="how often the feed's deviation is read and published"
    )


@dataclass
class PlantState:
    """What the controller knows of the cell's state, from the tasks it ran."""

    reflector_on: str | None = "c2"
    tool: Literal["unknown", "none", "drill", "spindle"] = "unknown"
    """"unknown" until a message mounts or removes the tool (the operator may have left one)."""
    docked: str | None = None
    unlocked: set[str] = field(default_factory=set)
    payload_kg: float | None = None
    """The tool load declared to the robot (set_tool); None until a message sets the tool."""
    tracking: str = "reflector"
    """The tracker's target: the 6DOF ``reflector`` or the ball prism ``smr``."""
    docked_joints: NDArray[np.float64] | None = None
    """The robot's axes when the first motion of the docked module began (`limits`)."""
    adjusted_to: dict[str, Pose] = field(default_factory=dict)
    """The reference each module was last adjusted to: the truth of its lock and undock."""
    resting: str | None = None
    """A module an adjust left at rest: the robot holds it under soft servo until the lock
    (`cell.controller.handlers.rest`)."""

    def __setattr__(self, name: str, value: object) -> None:
        if name == "docked":  # a new docking, or none: the excursion starts again
            object.__setattr__(self, "docked_joints", None)
        object.__setattr__(self, name, value)


@dataclass
class LoopTimings:
    """The controller's own time per compensation iteration, without motion, settling or
    the measurement window: ``compute_s`` the frames and the law, ``total_s`` that plus
    the journal's commit and the event's publication."""

    task_index: list[int] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    total_s: list[float] = field(default_factory=list)

    def record(self, task_index: int, compute_s: float, total_s: float) -> None:
        self.task_index.append(task_index)
        self.compute_s.append(compute_s)
        self.total_s.append(total_s)

    def of(self, task_index: int) -> tuple[list[float], list[float]]:
        """The (compute, total) times of one task's iterations."""
        rows = [
            (c, t)
            for i, c, t in zip(self.task_index, self.compute_s, self.total_s, strict=True)
            if i == task_index
        ]
        return [c for c, _ in rows], [t for _, t in rows]


class ControllerContext:
    """The `cell.tasks.TaskContext` of the controller, plus the cell's devices and frames."""

    def __init__(
        self,
        *,
        run_id: str,
        sequence: TaskSequence,
        store: Store,
        operator: Operator,
        clients: CellClients,
        relations: Relations,
        events: Events,
        clock: Clock,
        watchdog: Watchdog,
        settings: ControllerSettings | None = None,
        truth: TruthMonitor | None = None,
        plant: PlantState | None = None,
        feedforward: Feedforward | None = None,
    ) -> None:
        self.run_id = run_id
        self.sequence = sequence
        self.store = store
        self.operator = operator
        self.clients = clients
        self.relations = relations
        self.events = events
        self.clock = clock
        self.watchdog = watchdog
        self.settings = settings or ControllerSettings()
        self.truth = truth
        self.plant = plant or PlantState()
        self.feedforward = feedforward
        """A learnt payload-aware model (`cell execute --payload-model`), or None."""
        self.timings = LoopTimings()
        self._tracker_model: TrackerModel | None = None

    # -- cell.tasks.TaskContext ------------------------------------------------------------
    @property
    def simulation(self) -> bool:
        return self.clients.sim is not None

    def simulate(self, action: SimAction) -> None:
        """Have the simulated cell do what a message asked the operator to do."""
        sim = self.clients.sim
        if sim is None:
            return
        if action.action == "mount-reflector":
            assert action.body is not None  # the task checks made sure
            sim.mount_reflector(REFLECTOR, action.body, timeout_s=self.settings.device_timeout_s)
        elif action.action == "mount-tool":
            sim.mount_tool(action.tool, timeout_s=self.settings.device_timeout_s)
        else:
            sim.mount_tool(None, timeout_s=self.settings.device_timeout_s)

    # -- names ----------------------------------------------------------------------------
    @property
    def tracker_id(self) -> DeviceId:
        cell = self.relations.cell
        return DeviceId("tracker", cell.tracker.id)

    def task_id(self, index: int) -> str:
        task = self.sequence.tasks[index]
        return task.id or f"#{index + 1}"

    def location(self, name: str) -> tuple[Pose, str]:
        """A world pose by name: the task file's ``<location>``, else the store's latest probe."""
        location = self.sequence.references.location(name)
        if location is not None:
            return location.pose.to_pose(), f"<location> at line {location.sourceline}"
        saved = self.store.latest_location(name)
        if saved is None:
            raise ControllerError(
                f"location {name!r} is neither in the task file's <references> nor saved in "
                f"{self.store.path}; probe it first",
                code="missing_location",
            )
        return saved.pose, f"probed location #{saved.id} of {saved.created_at:%H:%M:%S} UTC"

    def reflector_mount(self, what: str) -> str:
        """The mount (c1, c2) the reflector is on, for a task that measures the robot."""
        on = self.plant.reflector_on
        if on not in REFLECTOR_MOUNTS:
            raise ControllerError(
                f"{what} measures the robot, but the reflector is on {on or 'nothing'}: "
                "a message must first have it mounted on c1 or c2",
                code="reflector",
            )
        return on

    def chain(self, point: str, what: str) -> PointChain:
        return self.relations.chain(point, self.reflector_mount(what))

    # -- the tracker's uncertainty ------------------------------------------------------------
    @property
    def tracker_model(self) -> TrackerModel:
        """The tracker's stated uncertainty model (`cell.uncertainty`), asked once per run.

        A tracker agent that states none is taken at the datasheet of the model the cell
        description names, with a note.
        """
        if self._tracker_model is None:
            ask = getattr(self.clients.tracker, "uncertainty_model", None)
            stated, why = None, "its client cannot ask"
            if ask is not None:
                try:
                    stated = ask(timeout_s=self.settings.device_timeout_s)
                except DeviceError as exc:  # an agent of protocol 1.3 has no such verb
                    why = str(exc)
            if stated is None:
                stated = datasheet(self.relations.cell.tracker.model)
                self.note(
                    f"the tracker states no uncertainty model ({why}); U(P) uses the "
                    f"{stated.model} datasheet the cell description names ({stated.source})",
                    None,
                )
            self._tracker_model = stated
        return self._tracker_model

    def window(self, task: CompensatedTask) -> float:
        """The task's averaging window, or the one the tracker's spectrum gives."""
        if task.window_s is not None:
            return task.window_s
        return choose_window(self.tracker_model)

    # -- waiting and watchdog ---------------------------------------------------------------
    def check(self) -> None:
        """Raise if the run must stop (operator abort, a device fault)."""
        self.watchdog.check()

    def sleep(self, seconds: float) -> None:
        self.check()
        self.clock.sleep(seconds)
        self.check()

    # -- journal and events ---------------------------------------------------------------
    def fault(self, error: DeviceError, task_index: int | None) -> None:
        """Journal a device fault or refusal and publish it (a full disk costs the journal
        line, never the event or the run's end)."""
        from cell.store import StoreError

        try:
            self.store.record_fault(self.run_id, error.device, error.code, error.reason, task_index)
        except StoreError as exc:
            log.error("the fault %s could not be journalled: %s", error, exc)
        self.events.publish(
            DeviceFault(
                t_s=self.events.now(),
                device=error.device,
                code=error.code,
                reason=error.reason,
                run_id=self.run_id,
                task_index=task_index,
            )
        )

    def saved(self, task_index: int, saved: SavedPose, subject: str | None = None) -> None:
        """Publish a calibration or location just saved in the store."""
        self.events.publish(
            PoseSaved(
                t_s=self.events.now(),
                run_id=self.run_id,
                task_id=self.task_id(task_index),
                kind=saved.kind,
                name=saved.name,
                subject=subject,
                pose=PoseModel.from_pose(saved.pose),
                residual_position_m=saved.residual_position_m,
                residual_rotation_rad=saved.residual_rotation_rad,
            )
        )

    def note(
        self, text: str, task_index: int | None, level: Literal["info", "warning"] = "info"
    ) -> None:
        self.events.publish(
            ControllerNote(
                t_s=self.events.now(),
                run_id=self.run_id,
                level=level,
                text=text,
                task_index=task_index,
            )
        )

    # -- simulation truth -------------------------------------------------------------------
    def truth_residual(
        self, reference: Pose, body: str, offset: Pose | None = None
    ) -> Residual | None:
        """Simulation only: the true errors of ``body`` (times ``offset``) against ``reference``."""
        if self.truth is None:
            return None
        try:
            true_pose = self.truth.pose(body)
        except Exception:  # truth only labels the report; it never stops a run
            return None
        if offset is not None:
            true_pose = true_pose @ offset
        error = pose_error(reference, true_pose)
        if not (math.isfinite(error.position_m) and math.isfinite(error.rotation_rad)):
            return None
        return Residual(position_m=error.position_m, rotation_rad=error.rotation_rad)


def truth_body(point: str, module: str | None = None) -> str:
    """The simulation's name of the body at a control point (`cell.simtruth.TruthMonitor`)."""
    if point == "capto":
        return f"{module}.capto" if module is not None else "chuck.capto"
    return point
