"""The cell protocol: every key expression and every message on the bus, in one place.

An agent and the controller import the same definitions from here, so the bus
has one source of truth. Units are SI and named in the fields (``_m``, ``_rad``,
``_s``); poses are `cell.pose_model.PoseModel` (position_m, scalar-first
quat_wxyz); frames follow docs/conventions.md.

Key tree (``<cell>`` is the cell description's id, e.g. ``lab``)::

    cell/<cell>/
    ├── <kind>/<id>/state        the device's state stream (latest value wins)
    ├── <kind>/<id>/event        the device's events, DeviceEvent (lossless queue)
    ├── <kind>/<id>/cmd/<verb>   a queryable: request → reply, or reply_err(ErrorReply)
    ├── alive/<kind>/<id>        liveliness token of each agent and of the controller
    ├── estop                    EStop, the one key everyone subscribes to
    ├── controller/event         ControllerEvent: the run, its tasks, compensation iterations,
    │                            saved poses, drilling, faults, notes ("Controller events" below)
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

Wire format: every payload (samples, query requests, replies and reply_err
payloads) is a 4-byte header, ``b"cj"`` then the protocol major and minor
version as one byte each, followed by the message's pydantic JSON. The ``j``
names the body encoding, so a later switch of encoding is detectable. A reader
refuses a payload of another major version with a message naming the sender's
device and both versions, never a silent misread. Minor versions only add
fields with defaults: an older reader ignores fields it does not know
(``extra="ignore"``), a newer reader fills the defaults. A command's query
carries its deadline (seconds remaining, little-endian float64) as the zenoh
attachment, so an agent can stop work that nobody waits for any more.

Why JSON: `cell bench bus --section encoding` measures pydantic JSON against
msgpack of the model's dict and a struct-packed hot path for TrackerSample
and RobotState in one run (table in docs/bus.md). pydantic decodes JSON in
Rust straight into the model and beats msgpack; a struct path that still
validates is within a few µs of it, one that skips validation is no faster
(pydantic's model_construct costs more than validating), and a struct
layout would turn every added field into a format change. Size does not
matter at the cell's rates (265 bytes at 250 Hz is 66 kB/s).

Controller events (``controller/event``, published with the EVENT QoS, so in
order and lossless) tell a run's story to every listener, the dashboard first:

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
- `DeviceFault` for a lost, stalled or faulted device and for every refused
  command (``code`` is the ErrorCode, e.g. ``interlock`` with the PLC's text).
- `ControllerNote` a line for the log (e.g. waiting for the beam to re-acquire).
- `RunFinished` closes the run with its status.

Protocol 1.1 added `RunStarted`, `RunFinished`, `PoseSaved`, `DeviationSample`,
`HoleDrilled` and the tolerance fields of `CompensationIteration`. A reader that
meets an event type it does not know (a newer controller) should not fail:
`decode_controller_event` returns it as `UnknownEvent`.

Protocol 1.2 added the PLC's ``estop`` command (`EStopRequest`), the tracker statuses
``acquiring`` and ``no_target`` and `TrackerSample.reason`, the error codes ``invalid``,
``beam_broken``, ``out_of_angle``, ``out_of_range`` and ``acquiring``, and the
simulation's truth and commands: ``sim/state/<kind>/<id>`` (`SIM_STATE_MODELS`),
``sim/alive/<kind>/<id>``, `BodyPose.seed`, `DrilledHole`, and the sim commands
``mount_tool``, ``break_beam`` and ``reset`` (docs/simulation.md).
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Sequence
from enum import StrEnum
from typing import Annotated, Literal, NamedTuple, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, RootModel, ValidationError, model_validator
from scipy.spatial.transform import Rotation

from cell.geometry import Pose, mean_pose
from cell.pose_model import PoseModel, Vector3

__all__ = [
    "ALIVE_KINDS",
    "COMMANDS",
    "DEVICE_KINDS",
    "PROTOCOL_VERSION",
    "SIM_COMMANDS",
    "SIM_STATE_MODELS",
    "STATE_MODELS",
    "Ack",
    "BodyPose",
    "Command",
    "CompensationIteration",
    "ControllerEvent",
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
    "HoleDrilled",
    "Keys",
    "Message",
    "ModuleState",
    "MotionResult",
    "MountReflector",
    "MountTool",
    "MoveRequest",
    "OutputsApplied",
    "ParsedKey",
    "PoseSaved",
    "ProcessImage",
    "ProtocolVersionError",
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
    "TrackerSample",
    "UnknownEvent",
    "command",
    "decode",
    "decode_controller_event",
    "decode_deadline",
    "describe_source",
    "encode",
    "encode_deadline",
    "parse_key",
]

PROTOCOL_VERSION = (1, 2)
"""(major, minor) of the cell protocol that this build speaks."""

ROOT = "cell"
DEVICE_KINDS = ("tracker", "robot", "plc", "module")
ALIVE_KINDS = (*DEVICE_KINDS, "controller", "dashboard")

M = TypeVar("M", bound=BaseModel)

# -- keys --------------------------------------------------------------------------------

_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _check_chunk(value: str, what: str) -> str:
    if not isinstance(value, str) or not _CHUNK.match(value):
        raise ValueError(
            f"{what} {value!r} cannot be part of a key expression: use letters, digits, "
            "'_', '-' and '.' only (no '/', '*', '$', '?', '#' or spaces)"
        )
    return value


def _check_kind(kind: str, allowed: tuple[str, ...] = DEVICE_KINDS) -> str:
    if kind not in allowed:
        raise ValueError(f"unknown device kind {kind!r}: expected one of {', '.join(allowed)}")
    return kind


class DeviceId(NamedTuple):
    """A device (or the controller) on the bus; prints as ``robot/r1``."""

    kind: str
    id: str

    def __str__(self) -> str:
        return f"{self.kind}/{self.id}"

    @classmethod
    def parse(cls, text: str) -> DeviceId:
        """``"robot/r1"`` → DeviceId("robot", "r1")."""
        kind, sep, ident = text.partition("/")
        if not sep:
            raise ValueError(f"device {text!r} must be written <kind>/<id>, e.g. robot/r1")
        return cls(_check_kind(kind, ALIVE_KINDS), _check_chunk(ident, "device id"))


class Keys:
    """Key expressions of one cell, all rooted at ``cell/<cell_id>/``."""

    __slots__ = ("cell_id", "root")

    def __init__(self, cell_id: str) -> None:
        self.cell_id = _check_chunk(cell_id, "cell id")
        self.root = f"{ROOT}/{cell_id}"

    def _device(self, device: DeviceId) -> str:
        _check_kind(device.kind)
        return f"{self.root}/{device.kind}/{_check_chunk(device.id, 'device id')}"

    def state(self, device: DeviceId) -> str:
        return f"{self._device(device)}/state"

    def event(self, device: DeviceId) -> str:
        return f"{self._device(device)}/event"

    def cmd(self, device: DeviceId, verb: str) -> str:
        return f"{self._device(device)}/cmd/{_check_chunk(verb, 'command verb')}"

    def alive(self, device: DeviceId) -> str:
        _check_kind(device.kind, ALIVE_KINDS)
        return f"{self.root}/alive/{device.kind}/{_check_chunk(device.id, 'device id')}"

    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def states(self, kind: str = "*") -> str:
        """All state streams, or those of one kind."""
        if kind != "*":
            _check_kind(kind)
        return f"{self.root}/{kind}/*/state"

    def events(self) -> str:
        """Every device's event key."""
        return f"{self.root}/*/*/event"

    def estop(self) -> str:
        return f"{self.root}/estop"

    def controller_event(self) -> str:
        return f"{self.root}/controller/event"

    def sim_body(self, body: str) -> str:
        return f"{self.root}/sim/body/{_check_chunk(body, 'body name')}"

    def sim_cmd(self, verb: str) -> str:
        return f"{self.root}/sim/cmd/{_check_chunk(verb, 'command verb')}"

    def sim_state(self, device: DeviceId) -> str:
        """The simulation truth a sim agent owns besides body poses (`SIM_STATE_MODELS`)."""
        _check_kind(device.kind)
        return f"{self.root}/sim/state/{device.kind}/{_check_chunk(device.id, 'device id')}"

    def sim_states(self, kind: str = "*") -> str:
        if kind != "*":
            _check_kind(kind)
        return f"{self.root}/sim/state/{kind}/*"

    def sim_bodies(self) -> str:
        return f"{self.root}/sim/body/*"

    def sim_alive(self, device: DeviceId) -> str:
        """Liveliness token of a simulated agent: present only when the cell is simulated."""
        _check_kind(device.kind)
        return f"{self.root}/sim/alive/{device.kind}/{_check_chunk(device.id, 'device id')}"

    def sim_alive_all(self) -> str:
        return f"{self.root}/sim/alive/**"

    def sim_all(self) -> str:
        return f"{self.root}/sim/**"


class ParsedKey(NamedTuple):
    """What a concrete key expression names; ``device`` is None outside device subtrees."""

    cell_id: str
    channel: str  # state, event, cmd, alive, estop, controller_event, sim
    device: DeviceId | None = None
    verb: str | None = None
    body: str | None = None


def parse_key(key: str) -> ParsedKey:
    """Parse a concrete key expression of the tree above, or raise `ValueError`."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"key {key!r} is not a cell key: expected {ROOT}/<cell-id>/...")
    cell_id, rest = parts[1], parts[2:]
    match rest:
        case [kind, ident, "state"] if kind in DEVICE_KINDS:
            return ParsedKey(cell_id, "state", DeviceId(kind, ident))
        case [kind, ident, "event"] if kind in DEVICE_KINDS:
            return ParsedKey(cell_id, "event", DeviceId(kind, ident))
        case [kind, ident, "cmd", verb] if kind in DEVICE_KINDS:
            return ParsedKey(cell_id, "cmd", DeviceId(kind, ident), verb=verb)
        case ["alive", kind, ident] if kind in ALIVE_KINDS:
            return ParsedKey(cell_id, "alive", DeviceId(kind, ident))
        case ["estop"]:
            return ParsedKey(cell_id, "estop")
        case ["controller", "event"]:
            return ParsedKey(cell_id, "controller_event")
        case ["sim", "body", body]:
            return ParsedKey(cell_id, "sim", body=body)
        case ["sim", "cmd", verb]:
            return ParsedKey(cell_id, "sim", verb=verb)
        case ["sim", "state" | "alive", kind, ident] if kind in DEVICE_KINDS:
            return ParsedKey(cell_id, "sim", DeviceId(kind, ident))
    raise ValueError(f"key {key!r} is not in the cell key tree (see cell.protocol)")


def describe_source(key: str) -> str:
    """Who publishes on ``key``, for messages: ``robot/r1 cmd/move_l``, ``robot/r1`` or the key."""
    try:
        parsed = parse_key(key)
    except ValueError:
        return str(key)
    if parsed.device is None:
        return str(key)
    if parsed.verb is not None:
        return f"{parsed.device} cmd/{parsed.verb}"
    return str(parsed.device)


# -- wire format ----------------------------------------------------------------------

_HEADER = struct.Struct("<2sBB")
_FORMAT_JSON = b"cj"
_PREFIX = _HEADER.pack(_FORMAT_JSON, *PROTOCOL_VERSION)
_DEADLINE = struct.Struct("<d")


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type; the text names the key."""


class ProtocolVersionError(DecodeError):
    """A payload from a sender that speaks another major version of the protocol."""

    def __init__(self, message: str, sender_version: tuple[int, int]) -> None:
        super().__init__(message)
        self.sender_version = sender_version


def encode(message: BaseModel) -> bytes:
    """Header plus the message's pydantic JSON (see the module docstring)."""
    return _PREFIX + message.__pydantic_serializer__.to_json(message)


def decode(
    payload: bytes | bytearray | memoryview,
    model: type[M],
    *,
    key: str = "",
    source: str | None = None,
    reader: str = "this process",
) -> M:
    """Decode one payload into ``model`` or raise `DecodeError` / `ProtocolVersionError`.

    ``key`` is where the payload came from, ``source`` who sent it (by default
    the device the key names), and ``reader`` names this side (``controller``,
    ``robot/r1``), so that the error says who must upgrade.
    """
    data = bytes(payload)
    if source is None:
        source = describe_source(key) if key else "the sender"
    where = f" on {key}" if key else ""
    if len(data) < _HEADER.size or data[:1] != b"c":
        raise DecodeError(
            f"{source} sent a payload{where} that is not a cell protocol message "
            f"(it has no 'c' header; first bytes {data[:8]!r})"
        )
    fmt, major, minor = _HEADER.unpack_from(data)
    ours_major, ours_minor = PROTOCOL_VERSION
    if major != ours_major:
        upgrade = reader if major > ours_major else source
        raise ProtocolVersionError(
            f"{source} speaks protocol {major}.{minor}, this {reader} speaks "
            f"{ours_major}.{ours_minor}{where}: upgrade {upgrade} so both sides run "
            "the same major version of the cell protocol",
            (major, minor),
        )
    if fmt != _FORMAT_JSON:
        raise DecodeError(
            f"{source} sent a payload{where} in encoding {fmt!r}; this {reader} reads only "
            f"{_FORMAT_JSON!r} (pydantic JSON)"
        )
    try:
        return model.model_validate_json(data[_HEADER.size :])
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(message)'}: {e['msg']}" for e in exc.errors()
        )
        raise DecodeError(
            f"{source} sent a payload{where} that is not a valid {model.__name__}: {problems}"
        ) from exc


def encode_deadline(timeout_s: float) -> bytes:
    """The query attachment: seconds the querier still waits (little-endian float64)."""
    return _DEADLINE.pack(timeout_s)


def decode_deadline(attachment: bytes | None) -> float | None:
    """Seconds remaining from a query attachment, or None when there is none."""
    if attachment is None or len(attachment) != _DEADLINE.size:
        return None
    (value,) = _DEADLINE.unpack(attachment)
    return value if math.isfinite(value) else None


# -- messages: common -----------------------------------------------------------------

Joints6 = Annotated[
    tuple[float, float, float, float, float, float], Field(description="axes 1-6, rad")
]


class Message(BaseModel):
    """Base of every message: immutable, finite floats, unknown fields ignored (minor versions)."""

    model_config = ConfigDict(frozen=True, extra="ignore", allow_inf_nan=False)


class StreamMessage(Message):
    """A sample of a stream: ``seq`` counts up per publisher, ``t_s`` is the device's clock."""

    seq: int = Field(ge=0, description="sample counter of the publisher; restarts at 0")
    t_s: float = Field(description="device time of the sample, s (monotonic, device clock)")


class Empty(Message):
    """The request of commands that take no arguments (start, stop)."""


class Ack(Message):
    """A command done; ``detail`` is for the operator's log."""

    detail: str = ""


class ErrorCode(StrEnum):
    """Known `ErrorReply` codes. The field is a plain string, so newer codes still decode."""

    BAD_REQUEST = "bad_request"
    INVALID = "invalid"  # well-formed, but not possible in the device's present state
    PROTOCOL = "protocol"
    BUSY = "busy"
    EXPIRED = "expired"
    INTERNAL = "internal"
    UNREACHABLE = "unreachable"
    JOINT_LIMIT = "joint_limit"
    STOPPED = "stopped"
    ESTOP = "estop"
    FAULT = "fault"
    INTERLOCK = "interlock"
    NO_TARGET = "no_target"
    MEASUREMENT = "measurement"
    BEAM_BROKEN = "beam_broken"
    OUT_OF_ANGLE = "out_of_angle"
    OUT_OF_RANGE = "out_of_range"
    ACQUIRING = "acquiring"


class ErrorReply(Message):
    """The payload of ``reply_err``: which device refused or failed, and why, for the operator."""

    device: str = Field(description="kind/id of the agent that answered, e.g. robot/r1")
    code: str = Field(description="an ErrorCode value")
    reason: str = Field(description="what went wrong and what to do, in words")


class DeviceEvent(Message):
    """Something a device wants logged: published on ``<kind>/<id>/event``."""

    t_s: float
    level: Literal["info", "warning", "fault"] = "info"
    code: str = ""
    text: str


# -- tracker ----------------------------------------------------------------------------

TrackerMode = Literal["6dof", "3dof"]
TrackerStatus = Literal[
    "ok", "beam_broken", "out_of_angle", "out_of_range", "stopped", "acquiring", "no_target"
]
"""Why a sample does or does not carry a reading: ``acquiring`` while the tracker re-locks
after a break (the distance meter re-initialises), ``no_target`` when no reflector is in
the beam's reach, ``stopped`` after the ``stop`` command."""


class TrackerSample(StreamMessage):
    """One tracker reading of the selected target, in the tracker frame (world).

    In 6DOF mode (LTD800 with a 6DOF reflector) ``T_world_reflector`` is set;
    in 3DOF mode (FARO ION, an SMR) only ``position_m``. A sample whose status
    is not ``ok`` carries neither.
    """

    target: str = Field(description="name of the reflector or SMR being tracked")
    mode: TrackerMode
    status: TrackerStatus
    T_world_reflector: PoseModel | None = None
    position_m: Vector3 | None = Field(None, description="3DOF: the SMR centre in world, m")
    sigma_position_m: float | None = Field(None, ge=0.0, description="1σ position, m")
    sigma_rotation_rad: float | None = Field(None, ge=0.0, description="1σ rotation, rad")
    reason: str = Field("", description="why a sample that is not ok carries no reading")

    @model_validator(mode="after")
    def _reading_matches_status(self) -> TrackerSample:
        if self.status == "ok":
            if self.mode == "6dof" and self.T_world_reflector is None:
                raise ValueError("an ok 6dof sample needs T_world_reflector")
            if self.mode == "3dof" and self.position_m is None:
                raise ValueError("an ok 3dof sample needs position_m")
        elif self.T_world_reflector is not None or self.position_m is not None:
            raise ValueError(f"a sample with status {self.status!r} carries no reading")
        return self

    @property
    def position(self) -> tuple[float, float, float] | None:
        """The measured position in either mode, m."""
        if self.T_world_reflector is not None:
            return self.T_world_reflector.position_m
        return self.position_m


class TrackerMeasure(Message):
    """Command ``measure``: average N samples or a time window (mean of rotations: thesis 3.2.5).

    The answer must come within the query's deadline; the agent stops
    collecting early enough to reply in time and says how many it got.
    """

    samples: int | None = Field(None, gt=0, description="number of ok samples to average")
    window_s: float | None = Field(None, gt=0.0, description="or: averaging window, s")
    min_samples: int = Field(1, gt=0, description="fewer ok samples than this is a failure")

    @model_validator(mode="after")
    def _one_of(self) -> TrackerMeasure:
        if (self.samples is None) == (self.window_s is None):
            raise ValueError("give exactly one of samples or window_s")
        return self


class TrackerMeasurement(Message):
    """The answer to ``measure``: the mean of the ok samples with their spread.

    The rotation mean is the chordal L2 mean (`cell.geometry.mean_pose`),
    not an average of quaternion components. ``std_position_m`` is
    sqrt(Σ‖p_i − p̄‖² / (n − 1)), the 3D spread; ``std_rotation_rad`` the same
    over the angles between each sample and the mean rotation.
    """

    target: str
    mode: TrackerMode
    status: TrackerStatus = "ok"
    n: int = Field(ge=0, description="ok samples averaged")
    n_rejected: int = Field(0, ge=0, description="samples in the window that were not ok")
    T_world_reflector: PoseModel | None = None
    position_m: Vector3 | None = None
    std_position_m: float = Field(0.0, ge=0.0)
    std_rotation_rad: float = Field(0.0, ge=0.0)
    t_first_s: float | None = None
    t_last_s: float | None = None

    @classmethod
    def from_samples(cls, samples: Sequence[TrackerSample]) -> TrackerMeasurement:
        """Average the ok samples of one target; status is the last failure when none is ok."""
        if not samples:
            raise ValueError("a measurement needs at least one sample")
        target, mode = samples[0].target, samples[0].mode
        mixed = {(s.target, s.mode) for s in samples} - {(target, mode)}
        if mixed:
            raise ValueError(f"samples mix targets or modes: {sorted({(target, mode), *mixed})}")
        good = [s for s in samples if s.status == "ok"]
        rejected = len(samples) - len(good)
        if not good:
            status = samples[-1].status
            return cls(target=target, mode=mode, status=status, n=0, n_rejected=rejected)
        positions = np.array([s.position for s in good], dtype=float)
        n = len(good)
        dof = max(n - 1, 1)
        mean_position = positions.mean(axis=0)
        std_position = math.sqrt(float(np.sum((positions - mean_position) ** 2)) / dof)
        common = {
            "target": target,
            "mode": mode,
            "n": n,
            "n_rejected": rejected,
            "t_first_s": good[0].t_s,
            "t_last_s": good[-1].t_s,
            "std_position_m": std_position if n > 1 else 0.0,
        }
        if mode == "3dof":
            return cls(position_m=tuple(float(v) for v in mean_position), **common)
        poses = [s.T_world_reflector.to_pose() for s in good if s.T_world_reflector is not None]
        mean = mean_pose(poses)
        rotations = Rotation.from_matrix(np.stack([p.rotation_matrix for p in poses]))
        angles = (rotations * mean.rotation.inv()).magnitude()
        std_rotation = math.sqrt(float(np.sum(angles**2)) / dof) if n > 1 else 0.0
        return cls(
            T_world_reflector=PoseModel.from_pose(mean), std_rotation_rad=std_rotation, **common
        )

    def pose(self) -> Pose:
        """The mean as a `Pose` (6DOF only)."""
        if self.T_world_reflector is None:
            raise ValueError(
                f"measurement of {self.target!r} ({self.mode}, status {self.status}) has no pose"
            )
        return self.T_world_reflector.to_pose()


class SelectTarget(Message):
    """Command ``select_target``: track another reflector or SMR."""

    target: str


# -- robot ------------------------------------------------------------------------------


class RobotState(StreamMessage):
    """The robot controller's report: reported flange pose in base, joints and status."""

    T_base_flange: PoseModel = Field(description="reported flange pose (TCP0) in base")
    joints_rad: Joints6
    moving: bool
    settled: bool = Field(description="standing still at a fine point, servo settled")
    tool: str = "tool0"
    soft_servo: bool = False
    fault: str | None = Field(None, description="why the controller is faulted, or None")


class MoveRequest(Message):
    """Commands ``move_l`` (linear) and ``move_j`` (joint interpolated) to a flange target.

    ``zone_m`` None is a fine point: the reply comes when the robot stands
    still and settled there. ``configuration`` is ABB confdata (cf1, cf4, cf6,
    cfx); None leaves the choice to the controller (ConfL\\Off).
    """

    T_base_flange: PoseModel = Field(description="target flange pose (TCP0) in base")
    speed_m_s: float = Field(gt=0.0, description="TCP speed, m/s")
    speed_rad_s: float | None = Field(None, gt=0.0, description="reorientation speed, rad/s")
    zone_m: float | None = Field(None, ge=0.0, description="corner zone radius, m; None = fine")
    configuration: tuple[int, int, int, int] | None = None


class MotionResult(Message):
    """The answer to a move: where the robot reports it ended, and how long it took."""

    T_base_flange: PoseModel
    joints_rad: Joints6
    duration_s: float = Field(ge=0.0)


class SetTool(Message):
    """Command ``set_tool``: the active tool (ABB tooldata: frame and load)."""

    name: str
    T_flange_tool: PoseModel = PoseModel(position_m=(0.0, 0.0, 0.0))
    mass_kg: float = Field(0.0, ge=0.0)
    cog_m: Vector3 = Field((0.0, 0.0, 0.0), description="centre of gravity in flange, m")


class SoftServo(Message):
    """Command ``soft_servo``: ABB SoftAct/SoftDeact; softness 0-100 % per axis (thesis app. A).

    Activating or deactivating takes about 0.5 s (thesis app. A); the agent
    replies when it has.
    """

    active: bool
    softness_percent: tuple[float, float, float, float, float, float] = (
        70.0,
        100.0,
        100.0,
        100.0,
        100.0,
        100.0,
    )


# -- plc --------------------------------------------------------------------------------

EtherCatState = Literal["INIT", "PREOP", "BOOT", "SAFEOP", "OP"]


class ProcessImage(StreamMessage):
    """The PLC's process image once per published cycle; ``seq`` is the cycle counter."""

    slaves: dict[str, EtherCatState] = Field(
        default_factory=dict, description="EtherCAT slave name → state machine state"
    )
    working_counter: int = Field(0, ge=0)
    expected_working_counter: int = Field(0, ge=0)
    inputs: dict[str, bool] = Field(default_factory=dict)
    outputs: dict[str, bool] = Field(default_factory=dict)
    estop: bool = False

    @property
    def bus_ok(self) -> bool:
        """All slaves in OP and the working counter as expected."""
        return self.working_counter == self.expected_working_counter and all(
            state == "OP" for state in self.slaves.values()
        )


class SetOutputs(Message):
    """Command ``set_outputs``: write named digital outputs; interlocks may refuse."""

    outputs: dict[str, bool] = Field(min_length=1)


class OutputsApplied(Message):
    """The answer to ``set_outputs``: the outputs as written, and the cycle that wrote them."""

    outputs: dict[str, bool]
    cycle: int = Field(ge=0)


class EStop(Message):
    """Published on ``cell/<cell>/estop``: active, by whom, and why.

    The PLC agent owns the key: it publishes on every change and once a second, so
    that a late subscriber learns the state within a second.
    """

    active: bool
    source: str = Field(description="who raised or cleared it: plc/p1, controller/main, operator")
    reason: str = ""
    t_s: float = Field(0.0, description="sender's clock, s")


class EStopRequest(Message):
    """Command ``estop`` of the PLC: raise or clear the cell's e-stop.

    Raising always succeeds and drops every output at once; clearing energises nothing
    (outputs must be requested again) and is refused while the safety chain is open.
    """

    active: bool
    source: str = Field("operator", description="who asks: operator, controller/main, ...")
    reason: str = ""


# -- module -----------------------------------------------------------------------------


class ModuleState(StreamMessage):
    """A passive fixture module (hexapod, pogo stick): docked to the robot, locked in place."""

    id: str
    kind: Literal["hexapod", "pogo"]
    locked: bool
    docked: bool


# -- simulation truth -------------------------------------------------------------------


class BodyPose(StreamMessage):
    """Simulation truth: the true pose of a body in world (``cell/<cell>/sim/body/<body>``)."""

    body: str = Field(description="flange, c2, chuck.capto, hexapod-1.capto, bushing, ...")
    T_world_body: PoseModel
    seed: int | None = Field(None, ge=0, description="seed of the simulated cell")


class SimTruth(StreamMessage):
    """Base of a sim agent's own truth on ``sim/state/<kind>/<id>``.

    ``seed`` is the seed of the simulated cell it belongs to: after a ``reset`` to a new
    seed, agents ignore truth that still carries the old one.
    """

    seed: int = Field(ge=0)


class DrilledHole(Message):
    """Simulation truth: where a hole was truly drilled, in the drill frame's coordinates.

    Positions are (x, y) on the plate's top surface, m: the tip at feed start (entry) and
    at the end of the feed (exit). ``hole_id`` is the nearest planned hole (None if none
    lies within its own diameter); the errors are in-plane distances from it.
    """

    hole_id: str | None
    planned_xy_m: tuple[float, float] | None
    entry_xy_m: tuple[float, float]
    exit_xy_m: tuple[float, float]
    pre_pressure: bool
    t_start_s: float
    t_end_s: float
    through: bool = Field(True, description="False when the feed stopped short of the depth")
    frame: str = Field("", description="the drill frame's id")

    @property
    def entry_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.entry_xy_m, self.planned_xy_m)

    @property
    def exit_error_m(self) -> float | None:
        if self.planned_xy_m is None:
            return None
        return math.dist(self.exit_xy_m, self.planned_xy_m)

    @property
    def position_error_m(self) -> float | None:
        """Error of the hole's centre: the mean of entry and exit against the plan."""
        if self.planned_xy_m is None:
            return None
        centre = (
            (self.entry_xy_m[0] + self.exit_xy_m[0]) / 2,
            (self.entry_xy_m[1] + self.exit_xy_m[1]) / 2,
        )
        return math.dist(centre, self.planned_xy_m)


class SimRobotTruth(SimTruth):
    """The robot agent's truth: its chuck, the sensors it drives, the holes it drilled.

    ``sensors`` are wires to the PLC's inputs (chuck_clamped, pre_pressure,
    depth_reached), which the PLC agent copies into its process image.
    """

    chuck_closed: bool
    chuck_holds: str | None = Field(description="a module id, drill, reflector, or None")
    tool: str | None = Field(None, description="the tool mounted in the chuck: drill or None")
    sensors: dict[str, bool] = Field(default_factory=dict)
    holes: tuple[DrilledHole, ...] = ()


class SimModuleTruth(SimTruth):
    """A module agent's truth: brake, docking, the wrench it puts on the chuck.

    ``force_N`` and ``torque_Nm`` act on the chuck at the module's capto origin
    ``at_m``, in world axes; the robot agent applies them to its compliance.
    """

    module: str
    docked: bool
    locked: bool
    sensors: dict[str, bool] = Field(default_factory=dict)
    force_N: Vector3 = (0.0, 0.0, 0.0)
    torque_Nm: Vector3 = (0.0, 0.0, 0.0)
    at_m: Vector3 = (0.0, 0.0, 0.0)
    wind_up_m: float = Field(0.0, ge=0.0, description="elastic deflection of the joints, m")


class SimTrackerTruth(SimTruth):
    """The tracker agent's truth: which body each reflector sits on, and the target it tracks."""

    reflectors: dict[str, str | None] = Field(default_factory=dict)
    selected: str


class SimPlcTruth(SimTruth):
    """The PLC agent's truth: what its I/O terminal drives on each output wire, and the
    robot bridge's enable bit (the hard-wired stop of thesis 7.1.2: off stops the robot)."""

    applied: dict[str, bool] = Field(default_factory=dict)
    robot_enabled: bool = True


class MountReflector(Message):
    """Sim command ``mount_reflector``: the operator moves a reflector or SMR onto a body.

    In a real cell a task's operator message asks for this; in simulation the
    sim world carries it out, so that the tracker then sees the reflector there.
    """

    target: str = Field(description="reflector or SMR name, as TrackerSample.target")
    body: str | None = Field(
        description="where it goes: c1, c2, chuck, a module id, the drill frame id; None "
        "takes it away"
    )


class MountTool(Message):
    """Sim command ``mount_tool``: the operator puts the drill in the chuck, or takes it out."""

    tool: Literal["drill"] | None


class SimBeamBreak(Message):
    """Sim command ``break_beam``: someone walks through the beam for ``duration_s``."""

    duration_s: float = Field(0.0, ge=0.0)


class SimReset(Message):
    """Sim command ``reset``: every sim agent rebuilds its model from the cell and ``seed``.

    Served by every simulated agent on the same key: a querier sends it to all of them
    (zenoh QueryTarget.ALL) and collects one `Ack` from each, whose ``detail`` names the
    device. Processes and sessions stay up, so a benchmark can run many seeded cells.
    """

    seed: int = Field(ge=0)


# -- controller events ------------------------------------------------------------------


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
    ε_p and ε_r are taken about P (thesis eqs. 4.15-4.16). S is what is commanded next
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
    report: str | None = Field(None, description="path of the run's report.json")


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


class ControllerNote(Message):
    """A line for the run's log that is neither a task's end nor a fault (a beam wait)."""

    event: Literal["note"] = "note"
    t_s: float
    run_id: str
    level: Literal["info", "warning"] = "info"
    text: str
    task_index: int | None = Field(None, ge=0)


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
        body = bytes(payload)[_HEADER.size :]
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


# -- commands and streams per kind -----------------------------------------------------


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
        Command("robot", "move_l", MoveRequest, MotionResult),
        Command("robot", "move_j", MoveRequest, MotionResult),
        Command("robot", "stop", Empty, Ack),
        Command("robot", "set_tool", SetTool, Ack),
        Command("robot", "soft_servo", SoftServo, Ack),
        Command("plc", "set_outputs", SetOutputs, OutputsApplied),
        Command("plc", "estop", EStopRequest, EStop),
    )
}

SIM_COMMANDS: dict[str, tuple[type[Message], type[Message]]] = {
    "mount_reflector": (MountReflector, Ack),  # the tracker agent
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
