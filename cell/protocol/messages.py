"""What every message shares: the bases, the generic replies, errors and device events."""

from __future__ import annotations

from enum import StrEnum
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Ack", "DeviceEvent", "Empty", "ErrorCode", "ErrorReply", "Message", "StreamMessage"]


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
