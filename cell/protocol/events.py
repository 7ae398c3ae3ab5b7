"""Controller events on ``controller/event``: the story of a run, for every listener.

Published with the EVENT QoS, so in order and lossless; the dashboard is the first reader.

- `RunStarted` opens a run: its id, task file, the task list (`RunTask`: id,
  kind, the module, frame or hole it acts on, a one-line summary), and the
  T_world_base and T_flange_reflector in force (a calibration or the cell
  description's nominal).
- `TaskStarted`, `TaskFinished`, `TaskFailed` per task, in sequence order.
- `CompensationIteration` per step of S = B·L⁻¹·R, exactly as journaled.
- `PoseSaved` whenever a calibration (T_world_base, T_flange_reflector,
  T_c2_capto, ...) or a probed location is saved in the store.
- `DeviationSample` while the robot holds still under a process load (drilling:
  thesis figs. 8.4-8.5): the measured controlled point L against its reference B.
- `HoleDrilled` per hole, planned and as measured, in the drill frame.
- `PathDeviation` after a path task (``polyline``): the measured error along the path,
  against the path it was meant to follow (seed 002, 3.3.2).
- `DeviceFault` for a lost, stalled or faulted device and for every refused
  command (``code`` is the ErrorCode, e.g. ``interlock`` with the PLC's text).
- `ControllerNote` a line for the log (e.g. waiting for the beam to re-acquire).
- `RunFinished` closes the run with its status.

A reader that meets an event type it does not know (a newer controller) should not
fail: `decode_controller_event` returns it as `UnknownEvent`.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal

from pydantic import Field, RootModel

from cell.pose_model import PoseModel, Vector3
from cell.protocol.codec import HEADER_SIZE, DecodeError, ProtocolVersionError, decode
from cell.protocol.keys import describe_source
from cell.protocol.messages import Message, Name, bounded_vector

__all__ = [
    "BallbarPolar",
    "CompensationIteration",
    "ControllerEvent",
    "ControllerEventModel",
    "ControllerNote",
    "DeviationSample",
    "DeviceFault",
    "HoleDrilled",
    "PathDeviation",
    "PoseSaved",
    "RunFinished",
    "RunStarted",
    "RunTask",
    "TaskFailed",
    "TaskFinished",
    "TaskStarted",
    "UnknownEvent",
    "decode_controller_event",
]


class TaskStarted(Message):
    event: Literal["task_started"] = "task_started"
    t_s: float
    run_id: str
    task_id: str
    task_kind: str = Field(description="calibrate, adjust, dock, drill, ...")
    task_index: int | None = Field(None, ge=0, description="position in the sequence, from 0")


class TaskFinished(Message):
    event: Literal["task_finished"] = "task_finished"
    t_s: float
    run_id: str
    task_id: str
    duration_s: float = Field(ge=0.0)
    task_index: int | None = Field(None, ge=0)
    iterations: int | None = Field(None, ge=0, description="corrections commanded")
    eps_p_m: float | None = Field(None, ge=0.0, description="the last measured ε_p")
    eps_r_rad: float | None = Field(None, ge=0.0, description="the last measured ε_r")


class TaskFailed(Message):
    """A task failed, or was ``aborted`` from outside (the operator, the e-stop)."""

    event: Literal["task_failed"] = "task_failed"
    t_s: float
    run_id: str
    task_id: str
    code: str
    reason: str
    task_index: int | None = Field(None, ge=0)
    status: Literal["failed", "aborted"] = "failed"


class CompensationIteration(Message):
    """One step of S = B·L⁻¹·R (thesis ch. 4) for the controlled point P, all in world.

    B reference, L measured, R reported, V = B·L⁻¹, S = V·R (the steer pose);
    ε_p and ε_r are taken about P (thesis eqs. 4.15-4.16), U(P) is L's expanded uncertainty
    and ``decision_rule`` how ε is accepted. S is what is commanded next
    (gain and saturation applied); the step that ends the loop commands nothing, and its
    S is R (the journal holds no S for it). ``status`` is the loop's after the step.
    """

    event: Literal["compensation_iteration"] = "compensation_iteration"
    t_s: float
    run_id: str
    task_id: str
    point: str = Field(description="the controlled frame, e.g. capto or bushing")
    iteration: int = Field(ge=0)
    B: PoseModel
    L: PoseModel
    R: PoseModel
    S: PoseModel
    V: PoseModel
    eps_p_m: float = Field(ge=0.0)
    eps_r_rad: float = Field(ge=0.0)
    within_tolerance: bool
    tolerance_position_m: float | None = Field(None, gt=0.0, description="a_p of the task, m")
    tolerance_rotation_rad: float | None = Field(None, gt=0.0, description="a_r of the task, rad")
    task_index: int | None = Field(None, ge=0)
    status: str = Field("running", description="cell.compensation.LoopStatus after the step")
    uncertainty_position_m: float | None = Field(
        None, ge=0.0, description="U(P) of L, position, k = 2 (cell.uncertainty)"
    )
    uncertainty_rotation_rad: float | None = Field(None, ge=0.0, description="U(P), rotation")
    decision_rule: Literal["simple", "guarded"] | None = Field(
        None, description="simple: ε ≤ a; guarded: ε + U ≤ a"
    )


class DeviceFault(Message):
    """A lost, stalled or faulted device, or a refused command (``code`` e.g. interlock)."""

    event: Literal["device_fault"] = "device_fault"
    t_s: float
    device: str
    code: str
    reason: str
    run_id: str | None = None
    task_index: int | None = Field(None, ge=0, description="the task it happened in")


class RunTask(Message):
    """One task of a run as `RunStarted` lists it."""

    id: str
    kind: str = Field(description="calibrate, message, probe, move, adjust, dock, ...")
    subject: str | None = Field(
        None, description="what it acts on: a module id, the drill frame id, a hole id"
    )
    summary: str = ""
    sourceline: int = Field(0, ge=0, description="its line in the task file")


class RunStarted(Message):
    """A run begins: its tasks and the calibration the controller uses for it.

    ``T_world_base`` and ``T_flange_reflector`` are those the compensation uses
    (the latest calibration in the store, or the cell description's nominal,
    as ``calibration`` says), so a viewer draws the robot where the controller
    believes it is.
    """

    event: Literal["run_started"] = "run_started"
    t_s: float
    run_id: str
    cell_id: str = ""
    task_file: str = ""
    tasks: tuple[RunTask, ...] = ()
    T_world_base: PoseModel
    T_flange_reflector: PoseModel | None = None
    calibration: str = Field("nominal", description="'nominal' or the store's calibration ids")
    simulated: bool = False
    first_task: int = Field(0, ge=0, description="index of the first task run (a resume)")


class RunFinished(Message):
    event: Literal["run_finished"] = "run_finished"
    t_s: float
    run_id: str
    status: Literal["completed", "failed", "aborted"]
    reason: str = ""
    report: str | None = Field(
        None, description="the run's report.json, relative to the runs folder (no host paths)"
    )


class PoseSaved(Message):
    """A calibration or a probed location saved in the store (thesis ch. 6, 8.4).

    Calibrations are named after the relation (``T_world_base``,
    ``T_flange_reflector``, ``T_c2_capto``); locations by the task's name for
    them (``hexapod-1.as-found``), with ``subject`` the module or frame probed.
    """

    event: Literal["pose_saved"] = "pose_saved"
    t_s: float
    run_id: str
    task_id: str
    kind: Literal["calibration", "location"]
    name: str
    subject: str | None = None
    pose: PoseModel
    residual_position_m: float | None = Field(None, ge=0.0)
    residual_rotation_rad: float | None = Field(None, ge=0.0)


class DeviationSample(Message):
    """The controlled point measured against its reference while the robot holds still.

    Published through a process step (drilling: pre-pressure, feed, retract;
    thesis figs. 8.4-8.5) at the rate the controller measures; B and L in world.
    """

    event: Literal["deviation_sample"] = "deviation_sample"
    t_s: float
    run_id: str
    task_id: str
    point: str = Field(description="the controlled frame, e.g. bushing")
    phase: str = Field("", description="what the process is doing: pressure, feed, retract")
    B: PoseModel
    L: PoseModel


class HoleDrilled(Message):
    """A drilled hole: planned and as measured (bushing during the feed), frame coordinates, m."""

    event: Literal["hole_drilled"] = "hole_drilled"
    t_s: float
    run_id: str
    task_id: str
    frame: str = Field(description="drill frame id")
    hole: str = Field(description="hole id in the cell description")
    planned_m: Vector3
    measured_m: Vector3
    depth_m: float | None = Field(None, ge=0.0)

    @property
    def error_m(self) -> float:
        """Distance between planned and measured centres in the plate's plane (frame x, y)."""
        return math.hypot(
            self.measured_m[0] - self.planned_m[0], self.measured_m[1] - self.planned_m[1]
        )


class BallbarPolar(Message):
    """Simulation truth: what the ballbar read during a ballbar task, for its polar plot.

    The deviation of the balls' distance from the ballbar's length at each angle about
    the pivot (in the circle's plane, from its start), per direction; at most 4096 points.
    """

    event: Literal["ballbar_polar"] = "ballbar_polar"
    t_s: float
    run_id: str = Field(max_length=128)
    task_id: str = Field(max_length=128)
    radius_m: float = Field(gt=0.0, le=100.0)
    direction: Literal["ccw", "cw"]
    angles_rad: list[Annotated[float, Field(ge=-10.0, le=10.0)]] = Field(max_length=4096)
    deviations_m: list[Annotated[float, Field(ge=-10.0, le=10.0)]] = Field(max_length=4096)
    rms_m: float = Field(ge=0.0, le=10.0)


class ControllerNote(Message):
    """A line for the run's log that is neither a task's end nor a fault (a beam wait)."""

    event: Literal["note"] = "note"
    t_s: float
    run_id: str
    level: Literal["info", "warning"] = "info"
    text: str
    task_index: int | None = Field(None, ge=0)


MAX_PATH_SAMPLES = 2000
"""The most samples a `PathDeviation` carries (the controller decimates to a few hundred)."""

PathError3 = bounded_vector(10.0, "m")


class PathDeviation(Message):
    """The error along a path just run (1.5): measured minus target at the same time.

    ``arc_m`` is where along the target path each sample falls, ``error_m`` the error
    there in world (x, y, z); ``correction_pass`` counts the corrections the program has
    had (0: the program as written). Decimated to at most a few hundred samples.
    """

    event: Literal["path_deviation"] = "path_deviation"
    t_s: float
    run_id: Name
    task_id: Name
    point: Name
    correction_pass: int = Field(0, ge=0, le=1000)
    arc_m: list[Annotated[float, Field(ge=-1e4, le=1e4)]] = Field(max_length=MAX_PATH_SAMPLES)
    error_m: list[PathError3] = Field(max_length=MAX_PATH_SAMPLES)  # type: ignore[valid-type]


ControllerEventModel = (
    RunStarted
    | RunFinished
    | TaskStarted
    | TaskFinished
    | TaskFailed
    | CompensationIteration
    | PoseSaved
    | DeviationSample
    | HoleDrilled
    | PathDeviation
    | BallbarPolar
    | DeviceFault
    | ControllerNote
)


class ControllerEvent(RootModel[Annotated[ControllerEventModel, Field(discriminator="event")]]):
    """Decode side of ``controller/event``; publish the member models themselves."""


class UnknownEvent(Message):
    """A controller event of a type this build does not know (from a newer controller)."""

    event: str
    t_s: float | None = None
    body: str = Field(description="the event's JSON as received")


_KNOWN_EVENTS = frozenset(
    model.model_fields["event"].default for model in ControllerEventModel.__args__
)


def decode_controller_event(
    payload: bytes | bytearray | memoryview, *, key: str = "", reader: str = "this process"
) -> ControllerEventModel | UnknownEvent:
    """Decode a ``controller/event`` payload; an event type unknown here is an `UnknownEvent`.

    A known type that does not validate, another major version or a payload
    that is not JSON still raise `DecodeError`, as `decode` does.
    """
    try:
        return decode(payload, ControllerEvent, key=key, reader=reader).root
    except ProtocolVersionError:
        raise
    except DecodeError:
        body = bytes(payload)[HEADER_SIZE:]
        try:
            data = json.loads(body)
        except ValueError:
            raise DecodeError(
                f"{describe_source(key) if key else 'the sender'} sent a controller event "
                f"that is not JSON{f' on {key}' if key else ''}"
            ) from None
        name = data.get("event") if isinstance(data, dict) else None
        if not isinstance(name, str) or name in _KNOWN_EVENTS:
            raise
        t_s = data.get("t_s")
        finite = isinstance(t_s, int | float) and math.isfinite(t_s)
        return UnknownEvent(
            event=name, t_s=float(t_s) if finite else None, body=body.decode("utf-8", "replace")
        )
