"""Each device kind's command verbs and state stream, and the simulation's."""

from __future__ import annotations

from typing import NamedTuple

from pydantic import BaseModel

from cell.protocol.events import ControllerEvent
from cell.protocol.keys import Keys
from cell.protocol.messages import Ack, DeviceEvent, Empty, Message, StreamMessage
from cell.protocol.module import ModuleState
from cell.protocol.plc import EStop, EStopRequest, OutputsApplied, ProcessImage, SetOutputs
from cell.protocol.realtime import MovePath, RealtimeStart, RealtimeState, RealtimeSummary
from cell.protocol.robot import (
    Heartbeat,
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
    TrackerSample,
    TrackerUncertainty,
)

__all__ = [
    "COMMANDS",
    "SIM_COMMANDS",
    "SIM_STATE_MODELS",
    "STATE_MODELS",
    "Command",
    "command",
    "streams",
]


class Command(NamedTuple):
    """A command verb of a device kind and its request and reply models."""

    kind: str
    verb: str
    request: type[Message]
    reply: type[Message]


COMMANDS: dict[tuple[str, str], Command] = {
    (c.kind, c.verb): c
    for c in (
        Command("tracker", "measure", TrackerMeasure, TrackerMeasurement),
        Command("tracker", "select_target", SelectTarget, Ack),
        Command("tracker", "start", Empty, Ack),
        Command("tracker", "stop", Empty, Ack),
        Command("tracker", "uncertainty", Empty, TrackerUncertainty),
        Command("robot", "move_l", MoveRequest, MotionResult),
        Command("robot", "move_j", MoveRequest, MotionResult),
        Command("robot", "stop", Empty, Ack),
        Command("robot", "set_tool", SetTool, Ack),
        Command("robot", "soft_servo", SoftServo, Ack),
        Command("robot", "lease", LeaseRequest, LeaseGrant),
        Command("robot", "release", LeaseRelease, Ack),
        Command("robot", "move_path", MovePath, MotionResult),
        Command("robot", "realtime_start", RealtimeStart, Ack),
        Command("robot", "realtime_stop", Empty, RealtimeSummary),
        Command("plc", "set_outputs", SetOutputs, OutputsApplied),
        Command("plc", "estop", EStopRequest, EStop),
    )
}

SIM_COMMANDS: dict[str, tuple[type[Message], type[Message]]] = {
    "mount_reflector": (MountReflector, Ack),  # the tracker agent
    "place_smr": (PlaceSmr, Ack),  # the tracker agent
    "break_beam": (SimBeamBreak, Ack),  # the tracker agent
    "mount_tool": (MountTool, Ack),  # the robot agent
    "reset": (SimReset, Ack),  # every sim agent
}
"""Verb → (request, reply) of the simulation's queryables under ``sim/cmd/``."""

SIM_STATE_MODELS: dict[str, type[SimTruth]] = {
    "tracker": SimTrackerTruth,
    "robot": SimRobotTruth,
    "plc": SimPlcTruth,
    "module": SimModuleTruth,
}
"""The truth each kind of sim agent publishes on ``sim/state/<kind>/<id>``."""

STATE_MODELS: dict[str, type[StreamMessage]] = {
    "tracker": TrackerSample,
    "robot": RobotState,
    "plc": ProcessImage,
    "module": ModuleState,
}


def command(kind: str, verb: str) -> Command:
    """The `Command` for ``kind``/``verb``, or `KeyError` listing the verbs of that kind."""
    try:
        return COMMANDS[(kind, verb)]
    except KeyError:
        verbs = ", ".join(v for k, v in COMMANDS if k == kind) or "none"
        raise KeyError(f"{kind} has no command {verb!r} (its commands: {verbs})") from None


def streams(keys: Keys) -> list[tuple[str, type[BaseModel]]]:
    """Every published (not queried) key expression of a cell, with its message model.

    Wildcards cover every device of a kind: each kind's state (`STATE_MODELS`) and sim
    truth (`SIM_STATE_MODELS`), the bodies' true poses, device events, robot heartbeats,
    the robots' real-time loop states, the controller's events and the e-stop. A new stream
    joins this list, and the tests that feed garbage and floods to every reader cover it
    without being told.
    """
    from cell.protocol.sim import BodyPose

    listed: list[tuple[str, type[BaseModel]]] = [
        (keys.estop(), EStop),
        (keys.heartbeats(), Heartbeat),
        (keys.realtimes(), RealtimeState),
        (keys.events(), DeviceEvent),
        (keys.controller_event(), ControllerEvent),
        (keys.sim_bodies(), BodyPose),
    ]
    listed += [(keys.states(kind), model) for kind, model in STATE_MODELS.items()]
    listed += [(keys.sim_states(kind), model) for kind, model in SIM_STATE_MODELS.items()]
    return listed
