"""Key expressions of the cell's bus: the key tree, devices, parsing a key back.

See the package docstring (`cell.protocol`) for the tree.
"""

from __future__ import annotations

import re
from typing import NamedTuple

__all__ = [
    "ALIVE_KINDS",
    "DEVICE_KINDS",
    "ROOT",
    "DeviceId",
    "Keys",
    "ParsedKey",
    "describe_source",
    "parse_key",
]

ROOT = "cell"
DEVICE_KINDS = ("tracker", "robot", "plc", "module")
ALIVE_KINDS = (*DEVICE_KINDS, "controller", "dashboard")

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

    def realtimes(self) -> str:
        """Every robot's real-time loop state."""
        return f"{self.root}/robot/*/realtime"

    def realtime(self, device: DeviceId) -> str:
        """The robot's real-time loop state (`cell.protocol.realtime.RealtimeState`)."""
        if device.kind != "robot":
            raise ValueError(f"only a robot runs a real-time loop, not {device}")
        return f"{self._device(device)}/realtime"

    def cmd(self, device: DeviceId, verb: str) -> str:
        return f"{self._device(device)}/cmd/{_check_chunk(verb, 'command verb')}"

    def heartbeat(self, device: DeviceId) -> str:
        """The lease holder's heartbeat to a robot (`cell.protocol.Heartbeat`)."""
        return f"{self._device(device)}/heartbeat"

    def heartbeats(self) -> str:
        """Every robot's heartbeat key."""
        return f"{self.root}/robot/*/heartbeat"

    def alive(self, device: DeviceId) -> str:
        _check_kind(device.kind, ALIVE_KINDS)
        return f"{self.root}/alive/{device.kind}/{_check_chunk(device.id, 'device id')}"

    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def alive_kind(self, kind: str) -> str:
        """Liveliness tokens of every agent of one kind (``controller``: every controller)."""
        _check_kind(kind, ALIVE_KINDS)
        return f"{self.root}/alive/{kind}/*"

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
    channel: str  # state, realtime, event, heartbeat, cmd, alive, estop, controller_event, sim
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
        case [kind, ident, "heartbeat"] if kind in DEVICE_KINDS:
            return ParsedKey(cell_id, "heartbeat", DeviceId(kind, ident))
        case ["robot", ident, "realtime"]:
            return ParsedKey(cell_id, "realtime", DeviceId("robot", ident))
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
