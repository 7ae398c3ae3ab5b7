"""The cell protocol: every key expression and every message on the bus, in one place.

An agent and the controller import the same definitions from here, so the bus
has one source of truth. Units are SI and named in the fields (``_m``, ``_rad``,
``_s``); poses are `cell.pose_model.PoseModel` (position_m, scalar-first
quat_wxyz); frames follow docs/conventions.md.

Key tree (``<cell>`` is the cell description's id, e.g. ``lab``)::

    cell/<cell>/
    ├── <kind>/<id>/state        the device's state stream (latest value wins)
    ├── robot/<id>/realtime      RealtimeState: the robot's real-time loop (`realtime`)
    ├── <kind>/<id>/event        the device's events, DeviceEvent (lossless queue)
    ├── robot/<id>/heartbeat     Heartbeat: the lease holder's cyclic heartbeat to the robot
    ├── <kind>/<id>/cmd/<verb>   a queryable: request → reply, or reply_err(ErrorReply)
    ├── alive/<kind>/<id>        liveliness token of each agent and of the controller
    ├── estop                    EStop, the one key everyone subscribes to
    ├── controller/event         ControllerEvent: the run, its tasks, compensation iterations,
    │                            saved poses, drilling, faults, notes (`cell.protocol.events`)
    └── sim/                     simulation only; the controller's control path never reads it
        ├── body/<body>          BodyPose: true pose of a body, published by the sim agent
        │                        that owns it, read by the sim tracker and the truth evaluator
        ├── state/<kind>/<id>    the sim agent's own truth (SIM_STATE_MODELS): chuck, wires,
        │                        contact wrenches, reflector mounts, drilled holes
        ├── alive/<kind>/<id>    liveliness token of each simulated agent: the cell is simulated
        └── cmd/<verb>           what an operator does by hand in a real cell (SIM_COMMANDS)

Device kinds are tracker, robot, plc and module; ``alive/`` also holds
``controller/<id>`` and ``dashboard/<id>`` (a dashboard or recorder: nobody
depends on it, a controller waits for it only so that a recording misses
nothing). Each kind's state message and command verbs are listed in
`STATE_MODELS` and `COMMANDS`.

One concept per module: `keys` (the tree above), `codec` (the wire format and
the command deadline), `messages` (the bases, replies and errors), one module per
device kind (`tracker`, `robot`, `plc`, `module`), `realtime` (the robot's path motion and
its real-time loop), `sim` (simulation truth and
commands), `events` (controller events) and `commands` (each kind's verbs and
stream). The protocol's versions and why it is JSON: docs/bus.md.
"""

from __future__ import annotations

from cell.protocol.codec import (
    HEADER_SIZE,
    PROTOCOL_VERSION,
    DecodeError,
    ProtocolVersionError,
    decode,
    decode_deadline,
    encode,
    encode_deadline,
)
from cell.protocol.commands import (
    COMMANDS,
    SIM_COMMANDS,
    SIM_STATE_MODELS,
    STATE_MODELS,
    Command,
    command,
    streams,
)
from cell.protocol.events import (
    BallbarPolar,
    CompensationIteration,
    ControllerEvent,
    ControllerEventModel,
    ControllerNote,
    DeviationSample,
    DeviceFault,
    HoleDrilled,
    PathDeviation,
    PoseSaved,
    RunFinished,
    RunStarted,
    RunTask,
    TaskFailed,
    TaskFinished,
    TaskStarted,
    UnknownEvent,
    decode_controller_event,
)
from cell.protocol.keys import (
    ALIVE_KINDS,
    DEVICE_KINDS,
    ROOT,
    DeviceId,
    Keys,
    ParsedKey,
    describe_source,
    parse_key,
)
from cell.protocol.messages import (
    MAX_TEXT,
    Ack,
    DeviceEvent,
    Empty,
    ErrorCode,
    ErrorReply,
    Message,
    StreamMessage,
)
from cell.protocol.module import ModuleState
from cell.protocol.plc import (
    EStop,
    EStopRequest,
    EtherCatState,
    OutputsApplied,
    ProcessImage,
    SetOutputs,
)
from cell.protocol.realtime import (
    ArcModel,
    LineModel,
    MovePath,
    PathModel,
    RealtimeStart,
    RealtimeState,
    RealtimeSummary,
)
from cell.protocol.robot import (
    Heartbeat,
    Joints6,
    LeaseGrant,
    LeaseRelease,
    LeaseRequest,
    MotionResult,
    MoveRequest,
    RobotState,
    SetTool,
    SoftServo,
)
from cell.protocol.sim import (
    BodyPose,
    DrilledHole,
    ModuleContact,
    MountReflector,
    MountTool,
    PlaceSmr,
    SimBeamBreak,
    SimModuleTruth,
    SimPlcTruth,
    SimReset,
    SimRobotTruth,
    SimTrackerTruth,
    SimTruth,
)
from cell.protocol.tracker import (
    SelectTarget,
    TrackerMeasure,
    TrackerMeasurement,
    TrackerMode,
    TrackerSample,
    TrackerStatus,
    TrackerUncertainty,
)

__all__ = [
    "ALIVE_KINDS",
    "COMMANDS",
    "DEVICE_KINDS",
    "HEADER_SIZE",
    "MAX_TEXT",
    "PROTOCOL_VERSION",
    "ROOT",
    "SIM_COMMANDS",
    "SIM_STATE_MODELS",
    "STATE_MODELS",
    "Ack",
    "ArcModel",
    "BallbarPolar",
    "BodyPose",
    "Command",
    "CompensationIteration",
    "ControllerEvent",
    "ControllerEventModel",
    "ControllerNote",
    "DecodeError",
    "DeviationSample",
    "DeviceEvent",
    "DeviceFault",
    "DeviceId",
    "DrilledHole",
    "EStop",
    "EStopRequest",
    "Empty",
    "ErrorCode",
    "ErrorReply",
    "EtherCatState",
    "Heartbeat",
    "HoleDrilled",
    "Joints6",
    "Keys",
    "LeaseGrant",
    "LeaseRelease",
    "LeaseRequest",
    "LineModel",
    "Message",
    "ModuleContact",
    "ModuleState",
    "MotionResult",
    "MountReflector",
    "MountTool",
    "MovePath",
    "MoveRequest",
    "OutputsApplied",
    "ParsedKey",
    "PathDeviation",
    "PathModel",
    "PlaceSmr",
    "PoseSaved",
    "ProcessImage",
    "ProtocolVersionError",
    "RealtimeStart",
    "RealtimeState",
    "RealtimeSummary",
    "RobotState",
    "RunFinished",
    "RunStarted",
    "RunTask",
    "SelectTarget",
    "SetOutputs",
    "SetTool",
    "SimBeamBreak",
    "SimModuleTruth",
    "SimPlcTruth",
    "SimReset",
    "SimRobotTruth",
    "SimTrackerTruth",
    "SimTruth",
    "SoftServo",
    "StreamMessage",
    "TaskFailed",
    "TaskFinished",
    "TaskStarted",
    "TrackerMeasure",
    "TrackerMeasurement",
    "TrackerMode",
    "TrackerSample",
    "TrackerStatus",
    "TrackerUncertainty",
    "UnknownEvent",
    "command",
    "decode",
    "decode_controller_event",
    "decode_deadline",
    "describe_source",
    "encode",
    "encode_deadline",
    "parse_key",
    "streams",
]
