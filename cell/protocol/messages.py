"""What every message shares: the bases, the generic replies, errors and device events."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

__all__ = [
    "MAX_TEXT",
    "Ack",
    "DeviceEvent",
    "Empty",
    "ErrorCode",
    "ErrorReply",
    "Message",
    "Name",
    "StreamMessage",
    "Text",
    "bounded_vector",
]

MAX_TEXT = 4000
"""The longest text a message carries (a reason, an event's words); a longer one is refused
on decode as out of range, like any other value a sender cannot mean."""

Name = Annotated[str, Field(max_length=128)]
"""A device, tool, target, body or lease name."""
Text = Annotated[str, Field(max_length=MAX_TEXT)]
"""Words for the operator."""


def bounded_vector(limit: float, unit: str) -> object:
    """A 3-vector whose components lie within ±``limit`` (in ``unit``): out-of-range values
    are refused on decode rather than fed into a model."""

    def check(value: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(v) and abs(v) <= limit for v in value):
            raise ValueError(f"components must lie within ±{limit:g} {unit}, got {value}")
        return value

    return Annotated[tuple[float, float, float], AfterValidator(check)]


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

    detail: Text = ""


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
    HELD = "held"  # the cell's lease is held by another controller
    LEASE = "lease"  # a command that needs the cell's lease came without it
    WATCHDOG = "watchdog"  # a motion stopped: its controller's heartbeat lapsed


class ErrorReply(Message):
    """The payload of ``reply_err``: which device refused or failed, and why, for the operator."""

    device: Name = Field(description="kind/id of the agent that answered, e.g. robot/r1")
    code: str = Field(max_length=64, description="an ErrorCode value")
    reason: Text = Field(description="what went wrong and what to do, in words")


class DeviceEvent(Message):
    """Something a device wants logged: published on ``<kind>/<id>/event``."""

    t_s: float
    level: Literal["info", "warning", "fault"] = "info"
    code: str = Field("", max_length=64)
    text: Text
